#include "interpreter/interpreter.h"

#include <cmath>
#include <cstring>
#include <algorithm>
#include <functional>
#include <optional>
#include <set>
#include <variant>

#include "graph/constants.h"
#include "graph/ops.h"
#include "graph/rewrite.h"
#include "graph/type_rules.h"
#include "interpreter/bf16_weights.h"
#include "interpreter/kernel_params.h"
#include "runtime/error.h"
#include "runtime/halting.h"
#include "runtime/vision_kernels.h"

namespace loopvla {

namespace {

// The float weight a quantized payload and its scales encode (passes/quantize.cpp).
std::vector<float> dequantize_weight(const Graph& g, const Node& n) {
  const WeightRef* payload = g.find_weight(attr_string(g.node(n.operands[0]), "name"));
  const WeightRef* scale_ref = g.find_weight(attr_string(g.node(n.operands[1]), "name"));
  const std::vector<float> scale = weight_floats(*scale_ref);
  const int64_t rows = n.type.dims[0], cols = n.type.dims[1];
  const auto* bytes = reinterpret_cast<const uint8_t*>(resident_bytes(*payload).data());
  std::vector<float> out(static_cast<size_t>(rows * cols));
  if (attr_string(n, "format") == "int8") {
    kernels::dequantize_int8(bytes, scale.data(), rows, cols, out.data());
  } else {
    kernels::dequantize_int4(bytes, scale.data(), rows, cols, attr_int(n, "group"), out.data());
  }
  return out;
}

bool is_projection(const Node& n) { return n.kind == OpKind::kLinear || n.kind == OpKind::kGateUpSwiglu; }

// Calls fn(user, operand index, operand) for every operand of every node, loop bodies included.
template <class Fn>
void for_each_operand(const Graph& g, const std::vector<ValueId>& block, const Fn& fn) {
  for (ValueId id : block) {
    const Node& n = g.node(id);
    for (size_t i = 0; i < n.operands.size(); ++i) fn(n, i, n.operands[i]);
    if (n.region) for_each_operand(g, n.region->nodes, fn);
  }
}

// The graph's compute precision (graph attribute `precision`, set by the cast_bf16 pass).
bool bf16_precision(const Graph& g) {
  const auto it = g.attrs().find("precision");
  return it != g.attrs().end() && std::holds_alternative<std::string>(it->second) && std::get<std::string>(it->second) == "bf16";
}

}  // namespace

Interpreter::Interpreter(const Graph& graph, int threads)
    : graph_(graph),
      bf16_compute_(bf16_precision(graph)),
      pool_(std::make_unique<ThreadPool>(threads > 0 ? threads : ThreadPool::default_threads())),
      pool_lock_(std::make_unique<std::mutex>()) {
  // The BF16 weights of linears packed from their bits; BF16 weights used by nothing else but
  // embeddings are never converted to f32 (a BF16 checkpoint is held at its own size).
  pack_bf16_weights();
  std::set<std::string> needs_f32;
  for_each_operand(graph, graph.top(), [&](const Node& user, size_t index, ValueId op) {
    const Node& w = graph.node(op);
    if (w.kind != OpKind::kWeight) return;
    const bool packed = index == 1 && is_projection(user) && packed_bf16_.count(op);
    const bool gathered = index == 0 && user.kind == OpKind::kEmbed && graph.find_weight(attr_string(w, "name"))->dtype == DType::kBF16;
    if (!packed && !gathered) needs_f32.insert(attr_string(w, "name"));
  });
  for (const auto& [name, ref] : graph.weights()) {
    if (!is_float_dtype(ref.dtype)) continue;  // quantized payloads are read raw by dequantize
    if (ref.dtype == DType::kBF16 && !needs_f32.count(name)) continue;
    Weight w;
    const std::span<const std::byte> bytes = resident_bytes(ref);
    const bool aligned = reinterpret_cast<uintptr_t>(bytes.data()) % alignof(float) == 0;
    if (ref.dtype == DType::kF32 && aligned) {
      w.data = reinterpret_cast<const float*>(bytes.data());
    } else {
      w.converted = weight_floats(ref);
      w.data = w.converted.data();
    }
    weights_.emplace(name, std::move(w));
  }
  pack_linear_weights();
}

const float* Interpreter::constant_floats(ValueId id) const {
  const Node& n = graph_.node(id);
  if (n.kind == OpKind::kWeight) return weights_.at(attr_string(n, "name")).data;  // (a bf16-only weight is never asked for)
  if (n.kind == OpKind::kDequantize) {
    // Dequantized once, when first read as floats (a reference run, or an op other than the int8
    // GEMM): the fast path multiplies by the codes, so it never expands a quantized model.
    auto it = folded_.find(id);
    if (it == folded_.end()) it = folded_.emplace(id, dequantize_weight(graph_, n)).first;
    return it->second.data();
  }
  return nullptr;
}

const Interpreter::RopeTables& Interpreter::vision_rope_tables(ValueId id) const {
  const Node& n = graph_.node(id);
  const std::string key = vision_rope_table_key(n);
  auto it = vision_rope_tables_.find(key);
  if (it != vision_rope_tables_.end()) return it->second;
  const int64_t patches = n.type.dims[0], head_dim = n.type.dims[2];
  const size_t count = static_cast<size_t>(patches * head_dim / 2);
  RopeTables t{std::vector<float>(count), std::vector<float>(count)};
  kernels::vision_rope_tables(head_dim, attr_ints(n, "grids"), attr_int(n, "merge"), attr_float(n, "theta"), t.cos.data(), t.sin.data());
  return vision_rope_tables_.emplace(key, std::move(t)).first->second;
}

// Every constant that a linear or fused projection multiplies by, in the fast path's layout.
void Interpreter::pack_linear_weights() {
  for_each_node(graph_, [&](ValueId id) {
    const Node& n = graph_.node(id);
    const int weight_operand = op_info(n.kind).weight_operand;
    if (weight_operand < 0) return;
    const ValueId w = n.operands[static_cast<size_t>(weight_operand)];
    if (packed_bf16_.count(w)) return;
    if (graph_.node(w).kind == OpKind::kDequantize) return pack_quantized_linear(w);
    const float* plain = constant_floats(w);
    if (plain == nullptr || packed_.count(w)) return;
    const auto& dims = graph_.node(w).type.dims;
    std::vector<float>& packed = packed_[w];
    packed.resize(static_cast<size_t>(kernels::packed_linear_floats(dims[0], dims[1])));
    kernels::pack_linear_weights(plain, dims[0], dims[1], packed.data());
  });
}

// A dequantize node a projection multiplies by: its payload and scales in the int8 GEMM's panels
// (the same packing codegen writes, so interpreter and generated runtime run the same kernel).
void Interpreter::pack_quantized_linear(ValueId id) {
  if (quantized_.count(id)) return;
  const Node& n = graph_.node(id);
  const WeightRef* payload = graph_.find_weight(attr_string(graph_.node(n.operands[0]), "name"));
  const std::vector<float> scale = weight_floats(*graph_.find_weight(attr_string(graph_.node(n.operands[1]), "name")));
  const int64_t rows = n.type.dims[0], cols = n.type.dims[1];
  QuantizedLinear& q = quantized_[id];
  q.bits = attr_string(n, "format") == "int8" ? 8 : 4;
  q.group = q.bits == 8 ? cols : attr_int(n, "group");
  q.codes.resize(static_cast<size_t>(kernels::quantized_panel_code_bytes(rows, cols, q.bits)));
  q.scales.resize(static_cast<size_t>(kernels::quantized_panel_scale_floats(rows, cols, q.group)));
  const auto* bytes = reinterpret_cast<const uint8_t*>(resident_bytes(*payload).data());
  kernels::pack_quantized_linear(bytes, scale.data(), rows, cols, q.bits, q.group, q.codes.data(), q.scales.data());
}

// Every BF16 weight constant a projection multiplies by, packed once from its bits (no f32 copy)
// as bf16 pairs, read from the file in parallel on the pool: the bf16 GEMM's operand in bf16
// compute, widened by the f32 GEMM as it loads them in f32 compute.
void Interpreter::pack_bf16_weights() {
  for_each_node(graph_, [&](ValueId id) {
    const Node& n = graph_.node(id);
    if (!is_projection(n)) return;
    const ValueId w = n.operands[1];
    const Node& weight = graph_.node(w);
    if (weight.kind != OpKind::kWeight || packed_bf16_.count(w)) return;
    const WeightRef& ref = *graph_.find_weight(attr_string(weight, "name"));
    if (ref.dtype == DType::kBF16) packed_bf16_.emplace(w, pack_bf16_weight(ref, pool_.get()));
  });
}

// One run: value storage, the bound sequence length, and the marks collected.
class Execution {
 public:
  Execution(const Interpreter& interp, const RunOptions& options)
      : in_(interp), g_(interp.graph_), options_(options), values_(g_.arena_size()) {}
  ~Execution() {
    for (HostTensor& t : values_) release(t.f32);
    for (auto& [id, t] : fused_norms_) release(t.f32);
    for (auto& [id, results] : loop_results_) {
      for (HostTensor& t : results) release(t.f32);
    }
  }
  Execution(const Execution&) = delete;
  Execution& operator=(const Execution&) = delete;

  std::map<std::string, HostTensor> run(const std::map<std::string, HostTensor>& inputs) {
    bind_inputs(inputs);
    execute_block(g_.top(), "");
    std::map<std::string, HostTensor> out = std::move(marks_);
    for (const auto& [name, id] : g_.outputs()) out[name] = value(id);
    return out;
  }

 private:
  void bind_inputs(const std::map<std::string, HostTensor>& inputs) {
    for (ValueId id : g_.top()) {
      const Node& n = g_.node(id);
      if (n.kind != OpKind::kInput) continue;
      const std::string& name = attr_string(n, "name");
      const auto it = inputs.find(name);
      if (it == inputs.end()) throw InputError("input '" + name + "' is required (" + type_to_string(n.type) + ")");
      const HostTensor& t = it->second;
      if (t.dtype != n.type.dtype) throw InputError("input '" + name + "' must be " + type_to_string(n.type));
      if (t.shape.size() != n.type.dims.size()) throw InputError("input '" + name + "' has shape " + shape_string(t.shape) + ", expected " + type_to_string(n.type));
      for (size_t d = 0; d < t.shape.size(); ++d) {
        const int64_t want = n.type.dims[d];
        if (want == kSeqDim) {
          if (seq_ == 0) seq_ = t.shape[d];
          if (t.shape[d] != seq_) throw InputError("input '" + name + "' has sequence length " + std::to_string(t.shape[d]) + " but another input has " + std::to_string(seq_));
        } else if (t.shape[d] != want) {
          throw InputError("input '" + name + "' has shape " + shape_string(t.shape) + ", expected " + type_to_string(n.type));
        }
      }
      values_[static_cast<size_t>(id)] = t;
    }
    if (seq_ < 1 || seq_ > g_.seq_bound()) {
      throw InputError("sequence length " + std::to_string(seq_) + " is outside 1.." + std::to_string(g_.seq_bound()) + " (the graph's bound)");
    }
  }

  std::vector<int64_t> concrete(const Type& t) const {
    std::vector<int64_t> dims = t.dims;
    for (int64_t& d : dims) if (d == kSeqDim) d = seq_;
    return dims;
  }

  const HostTensor& value(ValueId id) const { return values_[static_cast<size_t>(id)]; }

  const float* floats(ValueId id) const {
    if (const float* constant = in_.constant_floats(id)) return constant;
    return value(id).f32.data();
  }

  // Both layouts of a linear's weight operand: constants were packed at load; anything else is
  // packed here, once per run.
  kernels::LinearWeights linear_weights(ValueId id) {
    if (const auto it = in_.packed_bf16_.find(id); it != in_.packed_bf16_.end()) {
      kernels::LinearWeights w;
      (in_.bf16_compute_ ? w.bf16 : w.packed_bf16_values) = it->second.data();
      return w;
    }
    if (const auto it = in_.packed_.find(id); it != in_.packed_.end()) return {floats(id), it->second.data()};
    if (const auto it = in_.quantized_.find(id); it != in_.quantized_.end()) {
      const Interpreter::QuantizedLinear& q = it->second;
      const float* plain = options_.mode == kernels::Mode::kReference ? floats(id) : nullptr;  // the reference multiplies by the floats
      return {plain, nullptr, {q.codes.data(), q.scales.data(), q.bits, q.group, nullptr}};  // the context's scratch, not panel_scratch
    }
    const std::vector<int64_t> dims = concrete(g_.node(id).type);
    std::vector<float>& packed = packed_here_[id];
    packed.resize(static_cast<size_t>(kernels::packed_linear_floats(dims[0], dims[1])));
    kernels::pack_linear_weights(floats(id), dims[0], dims[1], packed.data());
    return {floats(id), packed.data()};
  }

  // The kernels' context: the interpreter's pool and this run's scratch, grown to `floats`.
  kernels::ExecContext context(int64_t floats) {
    std::vector<float>& scratch = in_.scratch_;
    if (scratch.size() < static_cast<size_t>(floats)) scratch.resize(static_cast<size_t>(floats));
    return {in_.pool_.get(), scratch.data(), static_cast<int64_t>(scratch.size())};
  }
  int threads() const { return in_.pool_->size(); }

  // The storage of value `id`, zeros; written(id): for a kernel that writes every element (the
  // buffer left as it last was).
  HostTensor& fresh(ValueId id, FloatBuffers::Contents contents = FloatBuffers::Contents::kZeros) {
    HostTensor& t = values_[static_cast<size_t>(id)];
    t.dtype = DType::kF32;
    t.shape = concrete(g_.node(id).type);
    const size_t count = static_cast<size_t>(t.element_count());
    if (t.f32.capacity() >= count) {  // a loop body's value of the last iteration: its storage again
      if (contents == FloatBuffers::Contents::kZeros) {
        t.f32.assign(count, 0.0f);
      } else {
        t.f32.resize(count);
      }
    } else {
      in_.buffers_.give(std::move(t.f32));
      t.f32 = in_.buffers_.take(count, contents);
    }
    return t;
  }
  HostTensor& written(ValueId id) { return fresh(id, FloatBuffers::Contents::kStale); }

  // A buffer of `count` zeros from the interpreter's kept ones (give it back with release).
  std::vector<float> buffer(int64_t count) { return in_.buffers_.take(static_cast<size_t>(count)); }
  void release(std::vector<float>& buffer) { in_.buffers_.give(std::move(buffer)); }
  void release(ValueId id) {
    release(values_[static_cast<size_t>(id)].f32);
    values_[static_cast<size_t>(id)] = HostTensor{};
  }

  // Values defined in `nodes` are released after their last use in the block (a use inside a loop
  // body counts at the loop), so peak memory is the live set, not the whole graph.
  std::vector<std::vector<ValueId>> release_schedule(const std::vector<ValueId>& nodes) const {
    std::map<ValueId, size_t> last_use;
    std::function<void(const Node&, size_t)> note = [&](const Node& n, size_t at) {
      for (ValueId op : n.operands) last_use[op] = at;
      if (n.region) for (ValueId inner : n.region->nodes) note(g_.node(inner), at);
    };
    for (size_t i = 0; i < nodes.size(); ++i) note(g_.node(nodes[i]), i);
    std::vector<std::vector<ValueId>> schedule(nodes.size());
    std::set<ValueId> defined(nodes.begin(), nodes.end());
    std::set<ValueId> kept;
    for (const auto& [name, id] : g_.outputs()) kept.insert(id);
    for (const auto& [id, at] : last_use) {
      if (defined.count(id) && !kept.count(id) && g_.node(nodes[at]).kind != OpKind::kYield) schedule[at].push_back(id);
    }
    return schedule;
  }

  void execute_block(const std::vector<ValueId>& nodes, const std::string& mark_suffix) {
    const auto schedule = release_schedule(nodes);
    for (size_t i = 0; i < nodes.size(); ++i) {
      const ValueId id = nodes[i];
      const Node& n = g_.node(id);
      if (n.kind == OpKind::kYield) return;  // the caller reads the yielded values
      if (!reshape_dying_value(id, schedule[i])) execute(id);
      if (options_.capture.count(id)) {
        const HostTensor& t = value(id);
        captured_[id].insert(captured_[id].end(), t.f32.begin(), t.f32.end());
      }
      if (options_.mark_all && n.attrs.count("mark")) {
        const std::string label = attr_string(n, "mark") + mark_suffix;
        marks_[label] = value(id);
        mark_order_.push_back(label);
      }
      for (ValueId dead : schedule[i]) release(dead);
    }
  }

  // A reshape whose operand, a value computed in this block, dies at it takes over the operand's
  // storage instead of copying it (the tower reshapes every q, k, v and attention output).
  bool reshape_dying_value(ValueId id, const std::vector<ValueId>& dying) {
    const Node& n = g_.node(id);
    if (n.kind != OpKind::kReshape) return false;
    const ValueId x = n.operands[0];
    const OpKind source = g_.node(x).kind;
    if (source == OpKind::kInput || source == OpKind::kWeight || source == OpKind::kBlockArg || in_.constant_floats(x) != nullptr) return false;
    if (std::find(dying.begin(), dying.end(), x) == dying.end()) return false;
    HostTensor& y = values_[static_cast<size_t>(id)];
    in_.buffers_.give(std::move(y.f32));
    y = std::move(values_[static_cast<size_t>(x)]);
    values_[static_cast<size_t>(x)] = HostTensor{};
    y.shape = concrete(n.type);
    return true;
  }

  void execute(ValueId id) {
    const Node& n = g_.node(id);
    switch (n.kind) {
      case OpKind::kInput:
      case OpKind::kWeight:
      case OpKind::kBlockArg:
        return;
      case OpKind::kEmbed: return run_embed(id);
      case OpKind::kRmsNorm: {
        HostTensor& y = written(id);
        const int64_t dim = y.shape.back();
        kernels::rms_norm(floats(n.operands[0]), y.element_count() / dim, dim, floats(n.operands[1]), attr_float(n, "eps"), y.f32.data());
        return;
      }
      case OpKind::kLinear: {
        HostTensor& y = written(id);
        const int64_t in = g_.node(n.operands[1]).type.dims[1];
        const int64_t out = y.shape.back(), rows = y.element_count() / out;
        const kernels::LinearWeights w = linear_weights(n.operands[1]);
        kernels::linear(options_.mode, floats(n.operands[0]), rows, in, w, out, n.operands.size() == 3 ? floats(n.operands[2]) : nullptr, y.f32.data(),
                        context(kernels::linear_context_scratch_floats(rows, in, threads())));
        return;
      }
      case OpKind::kAdd: return run_add(id);
      case OpKind::kAddRmsNorm: {
        HostTensor& sum = written(id);
        HostTensor norm;
        norm.shape = sum.shape;
        norm.f32 = in_.buffers_.take(static_cast<size_t>(sum.element_count()), FloatBuffers::Contents::kStale);
        const int64_t dim = sum.shape.back();
        kernels::add_rms_norm(floats(n.operands[0]), floats(n.operands[1]), sum.element_count() / dim, dim, floats(n.operands[2]), attr_float(n, "eps"),
                              sum.f32.data(), norm.f32.data());
        fused_norms_[id] = std::move(norm);
        return;
      }
      case OpKind::kFusedNorm: {
        values_[static_cast<size_t>(id)] = std::move(fused_norms_.at(n.operands[0]));
        return;
      }
      case OpKind::kMul: return elementwise2(id, kernels::mul);
      case OpKind::kLayerNorm: {
        HostTensor& y = fresh(id);
        const int64_t dim = y.shape.back();
        kernels::layer_norm(floats(n.operands[0]), y.element_count() / dim, dim, floats(n.operands[1]), floats(n.operands[2]),
                            attr_float(n, "eps"), y.f32.data());
        return;
      }
      case OpKind::kRelu: return elementwise1(id, kernels::relu);
      case OpKind::kSigmoid: return elementwise1(id, kernels::sigmoid);
      case OpKind::kSilu: return elementwise1(id, kernels::silu);
      case OpKind::kGelu: return elementwise1(id, kernels::gelu);
      case OpKind::kGeluTanh: return elementwise1(id, kernels::gelu_tanh);
      case OpKind::kReshape: {
        HostTensor& y = fresh(id);
        std::memcpy(y.f32.data(), floats(n.operands[0]), y.f32.size() * sizeof(float));
        return;
      }
      case OpKind::kRope: return run_rope(id);
      case OpKind::kAttention: return run_attention(id);
      case OpKind::kTokenPositions: return run_token_positions(id);
      case OpKind::kTokenTypes: return run_token_types(id);
      case OpKind::kGatherRows: return run_gather_rows(id);
      case OpKind::kScatterRows: return run_scatter_rows(id);
      case OpKind::kMeanRows: {
        HostTensor& y = fresh(id);
        kernels::mean_rows(floats(n.operands[0]), concrete(g_.node(n.operands[0]).type)[0], y.shape[0], y.f32.data());
        return;
      }
      case OpKind::kSliceRows: {
        HostTensor& y = fresh(id);
        const int64_t width = y.shape[1];
        std::memcpy(y.f32.data(), floats(n.operands[0]) + attr_int(n, "start") * width, y.f32.size() * sizeof(float));
        return;
      }
      case OpKind::kSliceCols: {
        HostTensor& y = fresh(id);
        const int64_t width = g_.node(n.operands[0]).type.dims.back(), count = y.shape.back();
        kernels::slice_cols(floats(n.operands[0]), y.element_count() / count, width, attr_int(n, "start"), count, y.f32.data());
        return;
      }
      case OpKind::kGateUpSwiglu: return run_gate_up_swiglu(id);
      case OpKind::kVisionPosEmbed: {
        HostTensor& y = fresh(id);
        const auto& table = g_.node(n.operands[0]).type.dims;
        const auto side = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(table[0]))));
        kernels::vision_pos_embed(floats(n.operands[0]), side, table[1], attr_ints(n, "grids"), attr_int(n, "merge"), y.f32.data());
        return;
      }
      case OpKind::kVisionRope: {
        HostTensor& y = fresh(id);
        if (n.operands.size() == 3) {  // the angles folded into cos / sin constants
          kernels::vision_rope_apply(floats(n.operands[0]), y.shape[0], y.shape[1], y.shape[2], floats(n.operands[1]), floats(n.operands[2]), y.f32.data());
          return;
        }
        const Interpreter::RopeTables& tables = in_.vision_rope_tables(id);
        kernels::vision_rope_apply(floats(n.operands[0]), y.shape[0], y.shape[1], y.shape[2], tables.cos.data(), tables.sin.data(), y.f32.data());
        return;
      }
      case OpKind::kSegmentAttention: return run_segment_attention(id);
      case OpKind::kStack: {
        HostTensor& y = fresh(id);
        const size_t part = y.f32.size() / n.operands.size();
        for (size_t i = 0; i < n.operands.size(); ++i) std::memcpy(y.f32.data() + i * part, floats(n.operands[i]), part * sizeof(float));
        return;
      }
      case OpKind::kDequantize: return;  // folded into a constant when the interpreter was built
      case OpKind::kLoopIndexEncoding: return run_loop_index_encoding(id);
      case OpKind::kSelectRow: return run_select_row(id);
      case OpKind::kLoop: return run_loop(id);
      case OpKind::kLoopHalting: {
        values_[static_cast<size_t>(id)] = halting_results_.at(n.operands[0]).at(attr_string(n, "field"));
        return;
      }
      case OpKind::kLoopResult: {
        values_[static_cast<size_t>(id)] = loop_results_.at(n.operands[0]).at(static_cast<size_t>(attr_int(n, "index")));
        return;
      }
      case OpKind::kYield:
      case OpKind::kCount:
        break;
    }
    throw std::logic_error("interpreter: unhandled op " + std::string(op_kind_name(n.kind)));
  }

  void elementwise1(ValueId id, void (*kernel)(const float*, float*, int64_t)) {
    const Node& n = g_.node(id);
    HostTensor& y = written(id);
    kernel(floats(n.operands[0]), y.f32.data(), y.element_count());
  }

  void elementwise2(ValueId id, void (*kernel)(const float*, const float*, float*, int64_t)) {
    const Node& n = g_.node(id);
    HostTensor& y = written(id);
    kernel(floats(n.operands[0]), floats(n.operands[1]), y.f32.data(), y.element_count());
  }

  void run_embed(ValueId id) {
    const Node& n = g_.node(id);
    const HostTensor& ids = value(n.operands[1]);
    const int64_t vocab = g_.node(n.operands[0]).type.dims[0];
    if (int64_t bad = 0; !kernels::ids_in_range(ids.i64.data(), static_cast<int64_t>(ids.i64.size()), vocab, &bad)) {
      throw InputError("token id " + std::to_string(ids.i64[static_cast<size_t>(bad)]) + " at position " + std::to_string(bad) + " is outside the vocabulary of " + std::to_string(vocab));
    }
    HostTensor& y = fresh(id);
    const Node& table = g_.node(n.operands[0]);
    const WeightRef* bf16_table = table.kind == OpKind::kWeight ? g_.find_weight(attr_string(table, "name")) : nullptr;
    if (bf16_table != nullptr && bf16_table->dtype == DType::kBF16) {
      return gather_bf16_rows(*bf16_table, ids.i64.data(), static_cast<int64_t>(ids.i64.size()), y.f32.data());  // held as bf16
    }
    kernels::embed(floats(n.operands[0]), y.shape.back(), ids.i64.data(), static_cast<int64_t>(ids.i64.size()), y.f32.data());
  }

  void run_rope(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = written(id);
    const int64_t heads = y.shape[1], head_dim = y.shape[2];
    const kernels::RopeParams p = rope_params_of(n, head_dim);
    std::vector<float> scratch = buffer(kernels::rope_scratch_floats(seq_, head_dim));
    const bool tables = n.operands.size() == 4;  // constant tables folded by fold_constants
    kernels::rope(p, floats(n.operands[0]), value(n.operands[1]).i64.data(), seq_, heads, tables ? floats(n.operands[2]) : nullptr,
                  tables ? floats(n.operands[3]) : nullptr, tables ? g_.node(n.operands[2]).type.dims[0] : 0, scratch.data(), y.f32.data());
    release(scratch);
  }

  void run_attention(ValueId id) {
    const Node& n = g_.node(id);
    const std::vector<int64_t> q = concrete(g_.node(n.operands[0]).type);
    const std::vector<int64_t> k = concrete(g_.node(n.operands[1]).type);
    HostTensor& y = written(id);
    const std::string& kind = attr_string(n, "mask");
    kernels::AttentionMask mask;
    mask.kind = kind == "causal" ? kernels::MaskKind::kCausal : kind == "structured" ? kernels::MaskKind::kStructured : kernels::MaskKind::kNone;
    if (mask.kind == kernels::MaskKind::kStructured) {
      mask.token_types = value(n.operands[3]).i64.data();
      mask.action_bidirectional = attr_int(n, "action_bidirectional") != 0;
    }
    kernels::attention(options_.mode, floats(n.operands[0]), floats(n.operands[1]), floats(n.operands[2]), q[0], k[0], q[1], k[1], q[2],
                       y.shape[2], static_cast<float>(attr_float(n, "scale")), mask, y.f32.data(),
                       context(kernels::attention_context_scratch_floats(k[0], q[2], threads())));
  }

  void run_segment_attention(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = fresh(id);
    const auto& segments = attr_ints(n, "segments");
    const int64_t longest = *std::max_element(segments.begin(), segments.end());
    kernels::segment_attention(options_.mode, floats(n.operands[0]), floats(n.operands[1]), floats(n.operands[2]), y.shape[1], y.shape[2],
                               static_cast<float>(attr_float(n, "scale")), segments, y.f32.data(),
                               context(kernels::attention_context_scratch_floats(longest, y.shape[2], threads())));
  }

  // a + b, where b is either the same shape or a trailing-dims tensor repeated over a's rows.
  void run_add(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = written(id);
    const Type& b = g_.node(n.operands[1]).type;
    int64_t b_count = 1;
    for (int64_t d : concrete(b)) b_count *= d;
    kernels::add_repeated(floats(n.operands[0]), y.element_count(), floats(n.operands[1]), b_count, y.f32.data());
  }

  void run_token_positions(ValueId id) {
    const Node& n = g_.node(id);
    const auto& wanted = attr_ints(n, "token_ids");
    const int64_t count = attr_int(n, "count");
    const auto& ids = value(n.operands[0]).i64;
    std::vector<int64_t> rows(static_cast<size_t>(count));
    const bool last = takes_last_occurrences(n);
    const auto seq = static_cast<int64_t>(ids.size()), wanted_count = static_cast<int64_t>(wanted.size());
    const int64_t found = last ? kernels::last_token_positions(ids.data(), seq, wanted.data(), wanted_count, rows.data(), count)
                               : kernels::token_positions(ids.data(), seq, wanted.data(), wanted_count, rows.data(), count);
    if (last ? found < count : found != count) {
      std::string list;
      for (int64_t t : wanted) list += (list.empty() ? "" : ",") + std::to_string(t);
      throw InputError("input_ids hold " + std::to_string(found) + " tokens with id " + list + " (" + n.name + ") but the model needs " +
                       (last ? "at least " : "exactly ") + std::to_string(count));
    }
    values_[static_cast<size_t>(id)] = HostTensor::ints({count}, std::move(rows));
  }

  void run_token_types(ValueId id) {
    const Node& n = g_.node(id);
    const auto& action = attr_ints(n, "action_ids");
    const auto& sufficiency = attr_ints(n, "sufficiency_ids");
    const auto& ids = value(n.operands[0]).i64;
    std::vector<int64_t> types(ids.size());
    kernels::token_types(ids.data(), static_cast<int64_t>(ids.size()), action.data(), static_cast<int64_t>(action.size()), sufficiency.data(),
                         static_cast<int64_t>(sufficiency.size()), types.data());
    values_[static_cast<size_t>(id)] = HostTensor::ints({static_cast<int64_t>(ids.size())}, std::move(types));
  }

  void run_gather_rows(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = fresh(id);
    const auto& rows = value(n.operands[1]).i64;
    kernels::gather_rows(floats(n.operands[0]), y.shape[1], rows.data(), static_cast<int64_t>(rows.size()), y.f32.data());
  }

  void run_scatter_rows(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = fresh(id);
    const auto& rows = value(n.operands[2]).i64;
    if (!kernels::scatter_rows(floats(n.operands[0]), y.shape[0], y.shape[1], floats(n.operands[1]), rows.data(), static_cast<int64_t>(rows.size()), y.f32.data())) {
      throw InputError(n.name + ": a row is outside the sequence");
    }
  }

  // The fused projection, then silu(gate) * up: the same kernels the unfused ops run.
  void run_gate_up_swiglu(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = written(id);
    const int64_t f = y.shape.back(), in = g_.node(n.operands[1]).type.dims[1], rows = y.element_count() / f;
    const kernels::LinearWeights w = linear_weights(n.operands[1]);
    kernels::gate_up_swiglu(options_.mode, floats(n.operands[0]), rows, in, w, f, n.operands.size() == 3 ? floats(n.operands[2]) : nullptr, y.f32.data(),
                            context(kernels::gate_up_swiglu_context_scratch_floats(rows, in, f, threads())));
  }

  void run_loop_index_encoding(ValueId id) {
    const Node& n = g_.node(id);
    HostTensor& y = fresh(id);
    kernels::loop_index_encoding(value(n.operands[0]).i64.at(0) + 1, y.shape[0], attr_float(n, "base"), y.f32.data());
  }

  // Row `iteration` of a stack (a per-iteration output, or a folded constant table); iterations
  // count from index_base (default 1).
  void run_select_row(ValueId id) {
    const Node& n = g_.node(id);
    const int64_t rows = g_.node(n.operands[0]).kind == OpKind::kWeight ? g_.node(n.operands[0]).type.dims[0] : value(n.operands[0]).shape[0];
    const int64_t base = n.attrs.count("index_base") ? attr_int(n, "index_base") : 1;
    const int64_t row = value(n.operands[1]).i64.at(0) - base;
    if (row < 0 || row >= rows) throw std::logic_error(n.name + ": iteration outside the stack");
    HostTensor& y = fresh(id);
    const size_t width = y.f32.size();
    std::memcpy(y.f32.data(), floats(n.operands[0]) + static_cast<size_t>(row) * width, width * sizeof(float));
  }


  void run_loop(ValueId id) {
    const Node& n = g_.node(id);
    const Region& body = *n.region;
    const size_t carried = n.operands.size();
    const int64_t bound = attr_int(n, "bound");
    std::optional<HaltingState> halting;
    if (n.attrs.count("recipe")) {
      halting.emplace(HaltingRecipe::parse(options_.recipe.empty() ? attr_string(n, "recipe") : options_.recipe, bound), bound, loop_selection(n));
    }
    for (size_t i = 0; i < carried; ++i) values_[static_cast<size_t>(body.args[i])] = copy_of(value(n.operands[i]));
    const Node& yield = g_.node(body.nodes.back());
    std::vector<std::vector<HostTensor>> per_iteration(yield.operands.size() - carried);
    for (int64_t it = 0; it < bound; ++it) {
      values_[static_cast<size_t>(body.args[carried])] = HostTensor::ints({}, {it});
      execute_block(body.nodes, ".iter" + std::to_string(it + 1));
      for (size_t e = carried; e < yield.operands.size(); ++e) per_iteration[e - carried].push_back(value(yield.operands[e]));
      std::vector<HostTensor> next;
      for (size_t i = 0; i < carried; ++i) next.push_back(take_yielded(body, yield, i));
      for (size_t i = 0; i < carried; ++i) {
        release(body.args[i]);
        values_[static_cast<size_t>(body.args[i])] = std::move(next[i]);
      }
      if (halting) {
        halting->push(value(yield.operands[static_cast<size_t>(attr_int(n, "halting_index"))]).f32.at(0));
        if (halting->should_stop()) break;
      }
    }
    std::vector<HostTensor>& results = loop_results_[id];
    for (size_t i = 0; i < carried; ++i) results.push_back(std::move(values_[static_cast<size_t>(body.args[i])]));  // (not read after the loop)
    for (auto& stack : per_iteration) results.push_back(stack_tensors(stack));
    values_[static_cast<size_t>(id)] = copy_of(results.front());
    if (halting) {
      halting->finish();
      record_halting(id, *halting);
    }
  }

  // A copy of t whose storage is one of the kept buffers (no fresh pages to fault in).
  HostTensor copy_of(const HostTensor& t) {
    HostTensor c;
    c.dtype = t.dtype;
    c.shape = t.shape;
    c.i64 = t.i64;
    if (!t.f32.empty()) {
      c.f32 = buffer(static_cast<int64_t>(t.f32.size()));
      std::memcpy(c.f32.data(), t.f32.data(), t.f32.size() * sizeof(float));
    }
    return c;
  }

  // The loop body's yielded value for carried slot i: moved out when nothing else reads it (it is
  // recomputed next iteration), copied when it is a block argument or yielded in another slot too.
  HostTensor take_yielded(const Region& body, const Node& yield, size_t i) {
    const ValueId v = yield.operands[i];
    const bool argument = std::find(body.args.begin(), body.args.end(), v) != body.args.end();
    const bool shared = std::count(yield.operands.begin(), yield.operands.end(), v) > 1;
    if (argument || shared) return copy_of(value(v));
    return std::move(values_[static_cast<size_t>(v)]);
  }

  void record_halting(ValueId loop, const HaltingState& h) {
    auto to_floats = [](const std::vector<double>& v) {
      return HostTensor::floats({static_cast<int64_t>(v.size())}, std::vector<float>(v.begin(), v.end()));
    };
    auto& fields = halting_results_[loop];
    fields["p"] = to_floats(h.p());
    fields["remaining"] = to_floats(h.remaining());
    fields["selected_iteration"] = HostTensor::ints({}, {h.selected()});
    fields["iterations_run"] = HostTensor::ints({}, {h.iterations()});
  }

  static HostTensor stack_tensors(const std::vector<HostTensor>& parts) {
    HostTensor out;
    out.dtype = parts.front().dtype;
    out.shape = parts.front().shape;
    out.shape.insert(out.shape.begin(), static_cast<int64_t>(parts.size()));
    for (const auto& p : parts) {
      out.f32.insert(out.f32.end(), p.f32.begin(), p.f32.end());
      out.i64.insert(out.i64.end(), p.i64.begin(), p.i64.end());
    }
    return out;
  }

  const Interpreter& in_;
  const Graph& g_;
  const RunOptions& options_;
  std::vector<HostTensor> values_;
  std::map<ValueId, std::vector<HostTensor>> loop_results_;
  std::map<ValueId, std::map<std::string, HostTensor>> halting_results_;
  std::map<std::string, HostTensor> marks_;
  std::map<ValueId, std::vector<float>> packed_here_;
  std::map<ValueId, HostTensor> fused_norms_;  // add_rms_norm's normalized output, until its fused_norm runs
  int64_t seq_ = 0;

 public:
  std::vector<std::string> mark_order_;
  std::map<ValueId, std::vector<float>> captured_;
};

std::map<std::string, HostTensor> Interpreter::run(const std::map<std::string, HostTensor>& inputs, const RunOptions& options) const {
  const std::lock_guard<std::mutex> one_run_at_a_time(*pool_lock_);
  return Execution(*this, options).run(inputs);
}

Interpreter::Traced Interpreter::run_traced(const std::map<std::string, HostTensor>& inputs, const RunOptions& options) const {
  const std::lock_guard<std::mutex> one_run_at_a_time(*pool_lock_);
  Execution execution(*this, options);
  Traced traced;
  traced.outputs = execution.run(inputs);
  traced.mark_order = std::move(execution.mark_order_);
  traced.captured = std::move(execution.captured_);
  return traced;
}

}  // namespace loopvla
