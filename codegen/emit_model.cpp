#include "codegen/emit_model.h"

#include <algorithm>
#include <cstdio>
#include <functional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "codegen/source_text.h"
#include "graph/constants.h"
#include "interpreter/kernel_params.h"
#include "passes/memory_plan.h"
#include "runtime/error.h"
#include "runtime/halting.h"

namespace loopvla::codegen {
namespace {

// Generated sources are checked in as golden files: every number is printed so that it parses
// back to the same bits, in a form that does not depend on the C library's locale.
std::string double_literal(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

std::string float_literal(float v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.9g", static_cast<double>(v));
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s + "f";
}

std::string int_list(const std::vector<int64_t>& values) {
  std::string s;
  for (size_t i = 0; i < values.size(); ++i) s += (i ? ", " : "") + std::to_string(values[i]);
  return s;
}

const char* c_type(DType t) { return t == DType::kI64 ? "int64_t" : "float"; }

class ModelEmitter {
 public:
  ModelEmitter(const Graph& g, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses, const EmitOptions& options)
      : g_(g), layout_(layout), uses_(uses), options_(options), plan_(plan_memory(g, options.max_seq_len)) {
    for (const PlannedBuffer& b : plan_.buffers) offset_[b.value] = b.offset;
    find_loop(g.top());
  }

  ModelSources run() {
    name_constants();
    name_inputs_and_outputs();
    Code forward;
    forward.indent = 1;
    emit_block(g_.top(), forward);
    emit_outputs(forward);
    ModelSources out;
    out.policy_h = policy_header();
    out.model_cpp = model_source(forward.text.str());
    return out;
  }

 private:
  // ---- names

  std::string unique(const std::string& raw) {
    static const std::set<std::string> reserved = {
        "S", "w", "h", "in", "out", "arena", "scratch", "it", "recipe", "k", "kFast", "bad", "and", "or", "not", "xor", "int", "float",
        "new", "delete", "default", "register", "union", "auto", "char", "const", "for", "if", "do", "while", "case", "switch", "return",
        "class", "struct", "template", "this", "true", "false", "void", "long", "short", "signed", "unsigned", "static", "extern",
        "operator", "public", "private", "protected", "goto", "try", "catch", "throw", "virtual", "volatile", "typename", "inline",
        "friend", "enum", "export", "bool", "double", "break", "continue", "sizeof", "namespace", "using", "concept", "requires"};
    std::string id = identifier(raw);
    if (reserved.count(id) || used_.count(id)) {
      int n = 2;
      while (used_.count(id + "_" + std::to_string(n))) ++n;
      id += "_" + std::to_string(n);
    }
    used_.insert(id);
    return id;
  }

  void name_constants() {
    for (const auto& [id, use] : uses_) {
      const Node& n = g_.node(id);
      const std::string base = unique(n.kind == OpKind::kWeight ? attr_string(n, "name") : n.name);
      if (use.plain) {
        plain_[id] = base;
        expr_[id] = "w." + base;
      }
      if (use.linear) linear_[id] = use.plain ? unique(base + "_packed") : base;
    }
  }

  void name_inputs_and_outputs() {
    for (ValueId id : g_.top()) {
      const Node& n = g_.node(id);
      if (n.kind != OpKind::kInput) continue;
      inputs_.push_back(id);
      input_field_[id] = identifier(attr_string(n, "name"));
      expr_[id] = "in->" + input_field_[id];
    }
    for (const auto& [name, id] : g_.outputs()) output_field_.push_back(identifier(name));
  }

  void find_loop(const std::vector<ValueId>& block) {
    for (ValueId id : block) {
      if (g_.node(id).kind != OpKind::kLoop) continue;
      if (loop_ != kNoValue) throw InputError("codegen: the graph has more than one loop; generated runtimes support one");
      loop_ = id;
      if (g_.node(id).attrs.count("recipe")) {
        default_recipe_ = HaltingRecipe::parse(attr_string(g_.node(id), "recipe"), attr_int(g_.node(id), "bound"));
      }
    }
  }

  bool has_halting() const { return loop_ != kNoValue && g_.node(loop_).attrs.count("recipe"); }

  // ---- shapes as C++ expressions (S is the run-time sequence length)

  std::string count_of(const Type& t, size_t dims) const {
    int64_t fixed = 1;
    bool seq = false;
    for (size_t i = 0; i < dims; ++i) {
      if (t.dims[i] == kSeqDim) seq = true;
      else fixed *= t.dims[i];
    }
    if (!seq) return std::to_string(fixed);
    return fixed == 1 ? "S" : "S * " + std::to_string(fixed);
  }
  std::string count(ValueId id) const { return count_of(g_.node(id).type, g_.node(id).type.dims.size()); }
  std::string rows(ValueId id) const { return count_of(g_.node(id).type, g_.node(id).type.dims.size() - 1); }
  std::string dim(ValueId id, size_t i) const {
    const int64_t d = g_.node(id).type.dims.at(i);
    return d == kSeqDim ? "S" : std::to_string(d);
  }
  std::string last(ValueId id) const { return dim(id, g_.node(id).type.dims.size() - 1); }

  const std::string& x(ValueId id) const {
    const auto it = expr_.find(id);
    if (it == expr_.end()) throw std::logic_error("codegen: value %" + std::to_string(id) + " used before it is defined");
    return it->second;
  }

  std::string linear_weights(ValueId id) const { return "w." + linear_.at(id); }

  // ---- the forward pass

  // Declares the arena buffer of `id` and returns its name.
  std::string declare(ValueId id, Code& c, const std::string& fallback_name = "value") {
    const Node& n = g_.node(id);
    const std::string name = unique(n.name.empty() ? fallback_name : n.name);
    const auto it = offset_.find(id);
    if (it == offset_.end()) throw std::logic_error("codegen: no arena offset for '" + n.name + "'");
    c.line(std::string(c_type(n.type.dtype)) + "* const " + name + " = " + (n.type.dtype == DType::kI64 ? "i64" : "f32") + "(arena, " +
           std::to_string(it->second) + ");  // " + type_to_string(n.type));
    expr_[id] = name;
    return name;
  }

  void emit_block(const std::vector<ValueId>& block, Code& c) {
    for (ValueId id : block) {
      const Node& n = g_.node(id);
      if (n.kind == OpKind::kInput || n.kind == OpKind::kWeight || n.kind == OpKind::kDequantize || n.kind == OpKind::kYield) continue;
      section_comment(n, c);
      emit_op(id, c);
    }
  }

  // A blank line and a heading where the layer (or head) a node belongs to changes.
  void section_comment(const Node& n, Code& c) {
    std::string section = n.name.substr(0, n.name.find('.', n.name.find('.') + 1));
    if (n.name.rfind("layers.", 0) != 0 && n.name.rfind("heads.", 0) != 0) section = n.name.substr(0, n.name.find('.'));
    if (n.name.rfind("heads.", 0) == 0 && section.find("final_norm") != std::string::npos) section = "heads";
    if (section == section_ || n.kind == OpKind::kLoop) return;
    section_ = section;
    c.blank();
    c.line("// " + section);
  }

  void emit_op(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    switch (n.kind) {
      case OpKind::kEmbed: {
        const std::string vocab = std::to_string(g_.node(op[0]).type.dims[0]);
        c.line("if (int64_t bad = 0; !k::ids_in_range(" + x(op[1]) + ", " + count(op[1]) + ", " + vocab + ", &bad)) {");
        c.line("  return fail(h, \"token id %lld at position %lld is outside the vocabulary of " + vocab + "\", static_cast<long long>(" +
               x(op[1]) + "[bad]), static_cast<long long>(bad));");
        c.line("}");
        const std::string y = declare(id, c);
        return c.line("k::embed(" + x(op[0]) + ", " + last(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
      }
      case OpKind::kRmsNorm: {
        const std::string y = declare(id, c);
        return c.line("k::rms_norm(" + x(op[0]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[1]) + ", " + double_literal(attr_float(n, "eps")) +
                      ", " + y + ");");
      }
      case OpKind::kLayerNorm: {
        const std::string y = declare(id, c);
        return c.line("k::layer_norm(" + x(op[0]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[1]) + ", " + x(op[2]) + ", " +
                      double_literal(attr_float(n, "eps")) + ", " + y + ");");
      }
      case OpKind::kLinear: {
        const std::string y = declare(id, c);
        const Type& w = g_.node(op[1]).type;
        return c.line("k::linear(kFast, " + x(op[0]) + ", " + rows(id) + ", " + std::to_string(w.dims[1]) + ", " + linear_weights(op[1]) + ", " +
                      std::to_string(w.dims[0]) + ", " + (op.size() == 3 ? x(op[2]) : "nullptr") + ", " + y + ");");
      }
      case OpKind::kGateUpSwiglu: {
        const std::string y = declare(id, c);
        const Type& w = g_.node(op[1]).type;
        note_scratch(kernels::gate_up_swiglu_scratch_floats(w.dims[0] / 2));
        return c.line("k::gate_up_swiglu(kFast, " + x(op[0]) + ", " + rows(id) + ", " + std::to_string(w.dims[1]) + ", " + linear_weights(op[1]) +
                      ", " + std::to_string(w.dims[0] / 2) + ", " + (op.size() == 3 ? x(op[2]) : "nullptr") + ", scratch, " + y + ");");
      }
      case OpKind::kAdd: {
        const std::string y = declare(id, c);
        if (count(op[1]) == count(id)) return c.line("k::add(" + x(op[0]) + ", " + x(op[1]) + ", " + y + ", " + count(id) + ");");
        return c.line("k::add_repeated(" + x(op[0]) + ", " + count(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
      }
      case OpKind::kAddRmsNorm: return emit_add_rms_norm(id, c);
      case OpKind::kFusedNorm: return;  // declared and written by its add_rms_norm
      case OpKind::kMul: return unary_or_binary(id, "k::mul", true, c);
      case OpKind::kRelu: return unary_or_binary(id, "k::relu", false, c);
      case OpKind::kSigmoid: return unary_or_binary(id, "k::sigmoid", false, c);
      case OpKind::kSilu: return unary_or_binary(id, "k::silu", false, c);
      case OpKind::kGelu: return unary_or_binary(id, "k::gelu", false, c);
      case OpKind::kGeluTanh: return unary_or_binary(id, "k::gelu_tanh", false, c);
      case OpKind::kReshape: {
        const std::string y = declare(id, c);
        return c.line("std::memcpy(" + y + ", " + x(op[0]) + ", " + bytes(id) + ");");
      }
      case OpKind::kRope: return emit_rope(id, c);
      case OpKind::kAttention: return emit_attention(id, c);
      case OpKind::kTokenPositions: {
        const std::string ids = constant_array(n.name + ".ids", attr_ints(n, "token_ids"));
        const std::string count_text = std::to_string(attr_int(n, "count"));
        const std::string y = declare(id, c);
        c.line("if (const int64_t found = k::token_positions(" + x(op[0]) + ", S, " + ids + ", " + std::to_string(attr_ints(n, "token_ids").size()) + ", " +
               y + ", " + count_text + "); found != " + count_text + ") {");
        c.line("  return fail(h, \"input_ids hold %lld tokens with id " + int_list(attr_ints(n, "token_ids")) + " (" + n.name +
               ") but the model needs exactly " + count_text + "\", static_cast<long long>(found));");
        return c.line("}");
      }
      case OpKind::kTokenTypes: {
        const std::string action = constant_array(n.name + ".action_ids", attr_ints(n, "action_ids"));
        const std::string sufficiency = constant_array(n.name + ".sufficiency_ids", attr_ints(n, "sufficiency_ids"));
        const std::string y = declare(id, c);
        return c.line("k::token_types(" + x(op[0]) + ", S, " + action + ", " + std::to_string(attr_ints(n, "action_ids").size()) + ", " + sufficiency +
                      ", " + std::to_string(attr_ints(n, "sufficiency_ids").size()) + ", " + y + ");");
      }
      case OpKind::kGatherRows: {
        const std::string y = declare(id, c);
        return c.line("k::gather_rows(" + x(op[0]) + ", " + last(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
      }
      case OpKind::kScatterRows: {
        const std::string y = declare(id, c);
        c.line("if (!k::scatter_rows(" + x(op[0]) + ", " + dim(id, 0) + ", " + last(id) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + count(op[2]) + ", " +
               y + ")) {");
        c.line("  return fail(h, \"" + n.name + ": a row is outside the sequence\");");
        return c.line("}");
      }
      case OpKind::kMeanRows: {
        const std::string y = declare(id, c);
        return c.line("k::mean_rows(" + x(op[0]) + ", " + dim(op[0], 0) + ", " + last(id) + ", " + y + ");");
      }
      case OpKind::kSliceRows: {
        const std::string y = declare(id, c);
        return c.line("std::memcpy(" + y + ", " + x(op[0]) + " + " + std::to_string(attr_int(n, "start")) + " * " + last(id) + ", " + bytes(id) + ");");
      }
      case OpKind::kSliceCols: {
        const std::string y = declare(id, c);
        return c.line("k::slice_cols(" + x(op[0]) + ", " + rows(id) + ", " + last(op[0]) + ", " + std::to_string(attr_int(n, "start")) + ", " + last(id) +
                      ", " + y + ");");
      }
      case OpKind::kLoopIndexEncoding: {
        const std::string y = declare(id, c);
        return c.line("k::loop_index_encoding(" + x(op[0]) + " + 1, " + last(id) + ", " + double_literal(attr_float(n, "base")) + ", " + y + ");");
      }
      case OpKind::kSelectRow: {
        const std::string y = declare(id, c);
        const int64_t base = n.attrs.count("index_base") ? attr_int(n, "index_base") : 1;
        const std::string row = base == 0 ? x(op[1]) : "(" + x(op[1]) + " - " + std::to_string(base) + ")";
        return c.line("std::memcpy(" + y + ", " + x(op[0]) + " + " + row + " * " + count(id) + ", " + bytes(id) + ");");
      }
      case OpKind::kLoop: return emit_loop(id, c);
      case OpKind::kLoopResult: return;  // declared before the loop, which writes it
      case OpKind::kLoopHalting: return emit_loop_halting(id, c);
      default: break;
    }
    throw InputError("codegen: op " + std::string(op_kind_name(n.kind)) + " ('" + n.name + "') has no generated form");
  }

  // The residual sum and, when its companion fused_norm is used, the normalized rows in one pass.
  void emit_add_rms_norm(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    ValueId companion = kNoValue;
    std::function<void(const std::vector<ValueId>&)> find = [&](const std::vector<ValueId>& block) {
      for (ValueId other : block) {
        if (g_.node(other).kind == OpKind::kFusedNorm && g_.node(other).operands[0] == id) companion = other;
        if (g_.node(other).region) find(g_.node(other).region->nodes);
      }
    };
    find(g_.top());
    const std::string sum = declare(id, c);
    if (companion == kNoValue) return c.line("k::add(" + x(op[0]) + ", " + x(op[1]) + ", " + sum + ", " + count(id) + ");");
    const std::string norm = declare(companion, c);
    c.line("k::add_rms_norm(" + x(op[0]) + ", " + x(op[1]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[2]) + ", " + double_literal(attr_float(n, "eps")) +
           ", " + sum + ", " + norm + ");");
  }

  std::string bytes(ValueId id) const { return count(id) + " * sizeof(" + c_type(g_.node(id).type.dtype) + ")"; }

  void unary_or_binary(ValueId id, const std::string& kernel, bool binary, Code& c) {
    const auto& op = g_.node(id).operands;
    const std::string y = declare(id, c);
    c.line(kernel + "(" + x(op[0]) + ", " + (binary ? x(op[1]) + ", " : "") + y + ", " + count(id) + ");");
  }

  std::string constant_array(const std::string& name, const std::vector<int64_t>& values) {
    const std::string id = "k" + camel(name);
    constants_ << "constexpr int64_t " << id << "[] = {" << int_list(values) << "};\n";
    return id;
  }

  void note_scratch(int64_t floats) { scratch_floats_ = std::max(scratch_floats_, floats); }

  void emit_rope(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    const int64_t heads = n.type.dims[1], head_dim = n.type.dims[2];
    const kernels::RopeParams p = rope_params_of(n, head_dim);
    const std::string params = rope_constant(p);
    note_scratch(kernels::rope_scratch_floats(options_.max_seq_len, head_dim));
    const bool tables = op.size() == 4;
    const std::string y = declare(id, c);
    c.line("k::rope(" + params + ", " + x(op[0]) + ", " + x(op[1]) + ", S, " + std::to_string(heads) + ", " + (tables ? x(op[2]) : "nullptr") + ", " +
           (tables ? x(op[3]) : "nullptr") + ", " + (tables ? std::to_string(g_.node(op[2]).type.dims[0]) : "0") + ", scratch, " + y + ");");
  }

  // One named constant per distinct set of rope parameters.
  std::string rope_constant(const kernels::RopeParams& p) {
    std::ostringstream body;
    body << "  p.theta = " << double_literal(p.theta) << ";\n  p.head_dim = " << p.head_dim << ";\n";
    if (p.scaling != kernels::RopeParams::Scaling::kNone) {
      body << "  p.scaling = k::RopeParams::Scaling::" << (p.scaling == kernels::RopeParams::Scaling::kLinear ? "kLinear" : "kLlama3") << ";\n";
      body << "  p.factor = " << double_literal(p.factor) << ";\n  p.low_freq_factor = " << double_literal(p.low_freq_factor) << ";\n";
      body << "  p.high_freq_factor = " << double_literal(p.high_freq_factor) << ";\n  p.original_max_positions = " << double_literal(p.original_max_positions)
           << ";\n";
    }
    if (!p.mrope_section.empty()) {
      body << "  p.mrope_section = {" << int_list(p.mrope_section) << "};\n  p.mrope_interleaved = " << (p.mrope_interleaved ? "true" : "false") << ";\n";
    }
    const auto it = rope_constants_.find(body.str());
    if (it != rope_constants_.end()) return it->second;
    const std::string name = "kRope" + std::to_string(rope_constants_.size());
    rope_constants_[body.str()] = name;
    constants_ << "const k::RopeParams " << name << " = [] {\n  k::RopeParams p;\n" << body.str() << "  return p;\n}();\n";
    return name;
  }

  void emit_attention(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    const std::string& kind = attr_string(n, "mask");
    std::string mask = "{k::MaskKind::kNone, nullptr, false}";
    if (kind == "causal") mask = "{k::MaskKind::kCausal, nullptr, false}";
    if (kind == "structured") {
      mask = "{k::MaskKind::kStructured, " + x(op[3]) + ", " + (attr_int(n, "action_bidirectional") != 0 ? "true" : "false") + "}";
    }
    const int64_t kv_bound = g_.node(op[1]).type.dims[0] == kSeqDim ? options_.max_seq_len : g_.node(op[1]).type.dims[0];
    note_scratch(kernels::attention_scratch_floats(kv_bound, g_.node(op[0]).type.dims[2]));
    const std::string y = declare(id, c);
    c.line("k::attention(kFast, " + x(op[0]) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + dim(op[0], 0) + ", " + dim(op[1], 0) + ", " + dim(op[0], 1) +
           ", " + dim(op[1], 1) + ", " + dim(op[0], 2) + ", " + last(id) + ", " + float_literal(static_cast<float>(attr_float(n, "scale"))) + ",");
    c.line("             " + mask + ", " + y + ", scratch);");
  }

  // The loop: the body once in C++, run up to N times; per-iteration outputs stacked as they come;
  // the halting rule (runtime/halting.h) breaks out.
  void emit_loop(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const Region& body = *n.region;
    const size_t carried = n.operands.size();
    const int64_t bound = attr_int(n, "bound");
    c.blank();
    c.line("// loop: the shared block, up to " + std::to_string(bound) + " iterations" + (has_halting() ? "; the halting rule decides when to stop" : ""));
    std::map<int64_t, std::string> results;  // loop_result index -> buffer
    for (ValueId user : g_.top()) {
      const Node& u = g_.node(user);
      if (u.kind == OpKind::kLoopResult && u.operands[0] == id) results[attr_int(u, "index")] = declare(user, c);
    }
    for (size_t i = 0; i < carried; ++i) {
      const std::string arg = declare(body.args[i], c, "loop_state" + (carried > 1 ? std::to_string(i) : std::string()));  // h(n-1)
      c.line("std::memcpy(" + arg + ", " + x(n.operands[i]) + ", " + bytes(body.args[i]) + ");");
    }
    expr_[body.args[carried]] = "it";
    if (has_halting()) c.line("h->halting.reset(recipe);");
    c.line("int64_t iterations = 0;");
    c.line("for (int64_t it = 0; it < " + std::to_string(bound) + "; ++it) {");
    c.indent++;
    section_.clear();
    emit_block(body.nodes, c);
    const Node& yield = g_.node(body.nodes.back());
    c.blank();
    c.line("// this iteration's outputs, then the carried state for the next");
    for (size_t e = carried; e < yield.operands.size(); ++e) {
      const auto r = results.find(static_cast<int64_t>(e));
      if (r == results.end()) continue;
      c.line("std::memcpy(" + r->second + " + it * " + count(yield.operands[e]) + ", " + x(yield.operands[e]) + ", " + bytes(yield.operands[e]) + ");");
    }
    for (size_t i = 0; i < carried; ++i) c.line("std::memcpy(" + x(body.args[i]) + ", " + x(yield.operands[i]) + ", " + bytes(body.args[i]) + ");");
    c.line("iterations = it + 1;");
    if (has_halting()) {
      c.line("h->halting.push(" + x(yield.operands[static_cast<size_t>(attr_int(n, "halting_index"))]) + "[0]);");
      c.line("if (h->halting.should_stop()) break;");
    }
    c.indent--;
    c.line("}");
    for (size_t i = 0; i < carried; ++i) {
      const auto r = results.find(static_cast<int64_t>(i));
      if (r != results.end()) c.line("std::memcpy(" + r->second + ", " + x(body.args[i]) + ", " + bytes(body.args[i]) + ");");
    }
    section_.clear();
  }

  void emit_loop_halting(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const std::string& field = attr_string(n, "field");
    if (field == "selected_iteration" || field == "iterations_run") {
      const std::string name = unique(n.name);
      c.line("const int64_t " + name + " = " + (field == "selected_iteration" ? "h->halting.selected()" : "h->halting.iterations()") + ";");
      expr_[id] = name;
      scalar_[id] = true;
      return;
    }
    const std::string y = declare(id, c);
    const std::string source = field == "p" ? "h->halting.p()" : "h->halting.remaining()";
    c.line("for (size_t i = 0; i < " + source + ".size(); ++i) " + y + "[i] = static_cast<float>(" + source + "[i]);");
  }

  // ---- outputs and their run-time shapes

  // The shape of output `id` as C++ expressions over the outputs struct (o->...).
  std::vector<std::string> output_shape(ValueId id) const {
    const Node& n = g_.node(id);
    std::vector<std::string> dims;
    for (int64_t d : n.type.dims) dims.push_back(d == kSeqDim ? "o->shape_seq_len" : std::to_string(d));
    const bool stacked = n.kind == OpKind::kLoopResult && attr_int(n, "index") >= static_cast<int64_t>(g_.node(n.operands[0]).operands.size());
    if (stacked || (n.kind == OpKind::kLoopHalting && attr_string(n, "field") == "p")) dims[0] = "o->shape_iterations";
    if (n.kind == OpKind::kLoopHalting && attr_string(n, "field") == "remaining") dims[0] = "o->shape_iterations + 1";
    return dims;
  }

  bool is_scalar(ValueId id) const { return scalar_.count(id) > 0; }

  void emit_outputs(Code& c) {
    c.blank();
    c.line("out->shape_seq_len = S;");
    if (loop_ != kNoValue) c.line("out->shape_iterations = iterations;");
    for (size_t i = 0; i < g_.outputs().size(); ++i) {
      const ValueId id = g_.outputs()[i].second;
      if (g_.node(id).kind == OpKind::kWeight || g_.node(id).kind == OpKind::kInput) {
        throw InputError("codegen: output '" + g_.outputs()[i].first + "' is a constant or an input; generated runtimes output computed values");
      }
      c.line("out->" + output_field_[i] + " = " + x(id) + ";");
    }
    c.line("return 0;");
  }

  std::string output_decl(size_t i) const {
    const ValueId id = g_.outputs()[i].second;
    const Node& n = g_.node(id);
    std::string shape;
    for (const auto& d : output_shape(id)) shape += (shape.empty() ? "" : ", ") + (d.rfind("o->", 0) == 0 ? d.substr(9) : d);
    if (is_scalar(id)) return "  int64_t " + output_field_[i] + ";  /* " + g_.outputs()[i].first + ": i64[] */";
    return "  const " + std::string(c_type(n.type.dtype)) + "* " + output_field_[i] + ";  /* " + g_.outputs()[i].first + ": " +
           std::string(dtype_name(n.type.dtype)) + "[" + shape + "] */";
  }

  std::string policy_header() const;
  std::string placeholder_macros() const;
  std::string model_source(const std::string& forward);
  std::string weights_struct() const;
  std::string bind_weights();
  std::string api() const;
  std::string summary() const;
  std::string recipe_literal() const;

  const Graph& g_;
  const WeightsLayout& layout_;
  const std::map<ValueId, ConstantUse>& uses_;
  EmitOptions options_;
  MemoryPlan plan_;
  std::map<ValueId, int64_t> offset_;
  std::map<ValueId, std::string> expr_, plain_, linear_, input_field_;
  std::map<ValueId, bool> scalar_;
  std::vector<ValueId> inputs_;
  std::vector<std::string> output_field_;
  std::set<std::string> used_;
  std::map<std::string, std::string> rope_constants_;
  std::ostringstream constants_;
  std::string section_;
  int64_t scratch_floats_ = 0;
  int64_t decoded_floats_ = 0;
  int64_t panel_scratch_floats_ = 0;
  ValueId loop_ = kNoValue;
  HaltingRecipe default_recipe_;
};


// ---- the files around the forward pass

std::string ModelEmitter::summary() const {
  std::set<std::string> anchors, shared;
  std::function<void(const std::vector<ValueId>&, bool)> collect = [&](const std::vector<ValueId>& block, bool in_loop) {
    for (ValueId id : block) {
      const Node& n = g_.node(id);
      if (n.region) collect(n.region->nodes, true);
      if (n.attrs.count("mark") && attr_string(n, "mark").rfind("layers.", 0) == 0) (in_loop ? shared : anchors).insert(attr_string(n, "mark"));
    }
  };
  collect(g_.top(), false);
  const auto arch = g_.attrs().find("architecture");
  std::ostringstream out;
  out << (arch != g_.attrs().end() ? std::get<std::string>(arch->second) : std::string("decoder")) << ": " << anchors.size() << " layer(s) before the loop";
  if (loop_ != kNoValue) {
    const Node& loop = g_.node(loop_);
    out << ", " << shared.size() << " shared layer(s) iterated up to " << attr_int(loop, "bound") << " times";
    if (loop.attrs.count("sufficiency_head")) out << ", action head and " << attr_string(loop, "sufficiency_head") << " sufficiency head after every iteration";
    if (has_halting()) out << ", default recipe " << attr_string(loop, "recipe");
  }
  out << ". Sequence length S: 1.." << options_.max_seq_len << "; arena " << plan_.arena_bytes << " bytes (memory plan at S = " << options_.max_seq_len
      << "); packed weights " << layout_.payload_bytes << " bytes.";
  return out.str();
}

std::string ModelEmitter::recipe_literal() const {
  const char* kinds[] = {"POLICY_RECIPE_FIXED", "POLICY_RECIPE_OPTIMAL", "POLICY_RECIPE_ADAPTIVE"};
  return std::string("{") + kinds[static_cast<int>(default_recipe_.kind)] + ", " + std::to_string(default_recipe_.fixed_iteration) + ", " +
         double_literal(default_recipe_.theta) + "}";
}

std::string wrap_comment(const std::string& text, const std::string& prefix) {
  std::string out, line = prefix;
  std::istringstream words(text);
  for (std::string word; words >> word;) {
    if (line.size() + word.size() + 1 > 100 && line != prefix) {
      out += line + "\n";
      line = prefix;
    }
    line += " " + word;
  }
  return out + line + "\n";
}

std::string ModelEmitter::policy_header() const {
  std::ostringstream h;
  h << "/* Generated by `loopvla codegen` from " << options_.source << ". Do not edit: regenerate instead.\n";
  h << wrap_comment(summary(), " *");
  h << " *\n * The C API of this model's runtime: policy_open maps and checks the packed weights once;\n"
       " * policy_step runs one control step without heap allocation or I/O; policy_close frees.\n */\n";
  h << "#ifndef LOOPVLA_POLICY_H\n#define LOOPVLA_POLICY_H\n\n#include <stddef.h>\n#include <stdint.h>\n\n#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n";
  const auto attr_or = [&](const char* key, int64_t fallback) {
    const auto it = g_.attrs().find(key);
    return it == g_.attrs().end() ? fallback : std::get<int64_t>(it->second);
  };
  h << "#define POLICY_MAX_SEQ_LEN " << options_.max_seq_len << "  /* S bound */\n";
  h << "#define POLICY_MAX_ITERATIONS " << (loop_ != kNoValue ? attr_int(g_.node(loop_), "bound") : 0) << "  /* N: the loop's bound (0: no loop) */\n";
  h << "#define POLICY_IMAGE_TOKEN_ID " << attr_or("image_token_id", -1) << "  /* M-RoPE image placeholder id (-1: none) */\n";
  // The same default as complete_inputs (importer/model_loader.cpp), so both compute the same ids.
  h << "#define POLICY_SPATIAL_MERGE " << std::max<int64_t>(1, attr_or("spatial_merge_size", 2)) << "\n";
  h << placeholder_macros() << "\n";
  h << "typedef struct policy_handle policy_handle;\n\n";
  h << "/* One control step's inputs; S = seq_len. */\ntypedef struct policy_inputs {\n  int64_t seq_len;\n";
  for (ValueId id : inputs_) {
    const Node& n = g_.node(id);
    h << "  const " << c_type(n.type.dtype) << "* " << input_field_.at(id) << ";  /* " << type_to_string(n.type) << " */\n";
  }
  h << "} policy_inputs;\n\n";
  h << "/* A step's outputs: pointers into the handle, valid until the next step or policy_close. */\ntypedef struct policy_outputs {\n";
  h << "  int64_t shape_seq_len;     /* S of the step */\n  int64_t shape_iterations;  /* iterations the loop ran */\n";
  for (size_t i = 0; i < output_field_.size(); ++i) h << output_decl(i) << "\n";
  h << "} policy_outputs;\n\n";
  h << "typedef enum policy_recipe_kind { POLICY_RECIPE_FIXED = 0, POLICY_RECIPE_OPTIMAL = 1, POLICY_RECIPE_ADAPTIVE = 2 } policy_recipe_kind;\n";
  h << "typedef struct policy_recipe {\n  policy_recipe_kind kind;\n  int64_t fixed_iteration;  /* fixed:k, 1..N */\n  double theta;             /* adaptive:theta, (0, 1] */\n} policy_recipe;\n\n";
  h << "/* Maps the packed weights file and checks its header, layout and checksum. NULL on failure, the\n"
       " * reason in error (error_size > 0). */\n"
       "policy_handle* policy_open(const char* weights_path, char* error, size_t error_size);\n"
       "/* One control step: 0 on success, else non-zero and policy_last_error says why. recipe NULL: the\n"
       " * model's default. Worst case: N iterations; no heap allocation, no I/O. */\n"
       "int policy_step(policy_handle* handle, const policy_inputs* inputs, const policy_recipe* recipe, policy_outputs* outputs);\n"
       "const char* policy_last_error(const policy_handle* handle);\n"
       "void policy_close(policy_handle* handle);\n\n"
       "/* \"fixed:K\", \"optimal\", \"adaptive\" or \"adaptive:THETA\"; 0 on success. */\n"
       "int policy_parse_recipe(const char* text, policy_recipe* recipe, char* error, size_t error_size);\n"
       "policy_recipe policy_default_recipe(void);\n\n"
       "/* Inputs and outputs by index, for generic tools (the policy program). */\n"
       "typedef enum policy_dtype { POLICY_F32 = 0, POLICY_I64 = 1 } policy_dtype;\n"
       "typedef struct policy_tensor {\n  const char* name;\n  policy_dtype dtype;\n  int rank;\n  int64_t shape[8]; /* input specs: -1 is S */\n  const void* data;\n} policy_tensor;\n"
       "int policy_input_count(void);\npolicy_tensor policy_input_spec(int index);\n"
       "int policy_set_input(policy_inputs* inputs, int index, const void* data);\n"
       "int policy_output_count(void);\npolicy_tensor policy_output(const policy_outputs* outputs, int index);\n\n"
       "#ifdef __cplusplus\n}\n#endif\n\n#endif\n";
  return h.str();
}

// What a caller needs to lay out a prompt: the placeholder ids and counts the placement ops look
// for, and the action chunk's shape.
std::string ModelEmitter::placeholder_macros() const {
  std::ostringstream out;
  for (ValueId id : g_.top()) {
    const Node& n = g_.node(id);
    if (n.kind != OpKind::kTokenPositions) continue;
    const char* role = n.name == "place.action_positions" ? "ACTION" : n.name == "place.sufficiency_positions" ? "SUFFICIENCY" : nullptr;
    if (role == nullptr) continue;
    out << "#define POLICY_" << role << "_TOKEN_ID " << attr_ints(n, "token_ids").front() << "  /* placeholder id in input_ids */\n";
    out << "#define POLICY_" << role << "_TOKENS " << attr_int(n, "count") << "  /* placeholders the prompt must hold */\n";
  }
  for (const auto& [name, id] : g_.outputs()) {
    if (name != "action" || g_.node(id).type.dims.size() != 2) continue;
    out << "#define POLICY_CHUNK " << g_.node(id).type.dims[0] << "  /* action chunk: steps */\n";
    out << "#define POLICY_ACTION_DIM " << g_.node(id).type.dims[1] << "  /* action chunk: degrees of freedom */\n";
  }
  return out.str();
}

std::string ModelEmitter::weights_struct() const {
  std::ostringstream out;
  out << "// Every constant the forward pass reads; bind_weights points them into the mapped file.\nstruct Weights {\n";
  for (const auto& [id, use] : uses_) {
    const Node& n = g_.node(id);
    const bool quantized = n.kind == OpKind::kDequantize;
    const std::string source = quantized ? n.name : "@" + attr_string(n, "name");
    Type as_f32 = n.type;  // the file holds every float constant as f32
    as_f32.dtype = DType::kF32;
    if (use.plain) out << "  const float* " << plain_.at(id) << " = nullptr;  // " << type_to_string(as_f32) << " " << source << (quantized ? " (decoded at open)" : "") << "\n";
    if (use.linear) {
      out << "  k::LinearWeights " << linear_.at(id) << ";  // " << type_to_string(as_f32) << " " << source
          << (quantized ? ", " + attr_string(n, "format") + " panels for k::linear" : ", packed for k::linear") << "\n";
    }
  }
  out << "};\n";
  return out.str();
}

std::string ModelEmitter::bind_weights() {
  std::ostringstream out;
  out << "void bind_weights(const std::byte* payload, [[maybe_unused]] float* decoded, [[maybe_unused]] float* panel_scratch, Weights& w) {\n";
  for (const auto& [id, use] : uses_) {
    const Node& n = g_.node(id);
    if (n.kind == OpKind::kWeight) {
      const std::string& name = attr_string(n, "name");
      if (use.plain) out << "  w." << plain_.at(id) << " = floats_at(payload, " << layout_.find(name, Layout::kFloats).offset << ");\n";
      if (use.linear) out << "  w." << linear_.at(id) << ".packed = floats_at(payload, " << layout_.find(name, Layout::kLinear).offset << ");\n";
      continue;
    }
    const std::string& payload_name = attr_string(g_.node(n.operands[0]), "name");
    const std::string& scale_name = attr_string(g_.node(n.operands[1]), "name");
    if (use.linear) {
      const PackedEntry& codes = layout_.find(payload_name, Layout::kQuantizedCodes);
      out << "  w." << linear_.at(id) << ".quantized = {bytes_at(payload, " << codes.offset << "), floats_at(payload, "
          << layout_.find(scale_name, Layout::kQuantizedScales).offset << "), " << codes.quantized.bits << ", " << codes.quantized.group
          << ", panel_scratch};  // " << n.name << ": dequantized a block of panels at a time\n";
      panel_scratch_floats_ = std::max(panel_scratch_floats_, kernels::quantized_panel_scratch_floats(codes.quantized.cols));
    }
    if (!use.plain) continue;
    const int64_t rows = n.type.dims[0], cols = n.type.dims[1];
    const int64_t payload = layout_.find(payload_name, Layout::kRaw).offset;
    const int64_t scale = layout_.find(scale_name, Layout::kRaw).offset;
    const std::string dims = std::to_string(rows) + ", " + std::to_string(cols);
    out << "  {  // " << n.name << ": " << attr_string(n, "format") << " payload and scales, decoded once here\n";
    out << "    std::vector<float> plain(" << rows * cols << ");\n";
    if (attr_string(n, "format") == "int8") {
      out << "    k::dequantize_int8(bytes_at(payload, " << payload << "), floats_at(payload, " << scale << "), " << dims << ", plain.data());\n";
    } else {
      out << "    k::dequantize_int4(bytes_at(payload, " << payload << "), floats_at(payload, " << scale << "), " << dims << ", " << attr_int(n, "group")
          << ", plain.data());\n";
    }
    out << "    std::memcpy(decoded + " << decoded_floats_ << ", plain.data(), plain.size() * sizeof(float));\n";
    out << "    w." << plain_.at(id) << " = decoded + " << decoded_floats_ << ";\n";
    decoded_floats_ += (rows * cols + 15) / 16 * 16;
    out << "  }\n";
  }
  out << "}\n";
  return out.str();
}

std::string ModelEmitter::model_source(const std::string& forward) {
  const std::string bind = bind_weights();
  std::ostringstream m;
  m << "// Generated by `loopvla codegen` from " << options_.source << ". Do not edit: regenerate instead.\n";
  m << wrap_comment(summary(), "//");
  m << "//\n// The forward pass calls the runtime kernels (runtime/kernels.h) on buffers of one arena whose\n"
       "// offsets come from the memory plan; the loop below is the IR's loop, its break the halting rule\n"
       "// (runtime/halting.h). Outputs are bit-identical to `loopvla run` on the same model file.\n";
  m << "#include <cstdarg>\n#include <cstdio>\n#include <cstring>\n#include <exception>\n#include <vector>\n\n"
       "#include \"policy.h\"\n#include \"runtime/error.h\"\n#include \"runtime/halting.h\"\n#include \"runtime/kernels.h\"\n#include \"runtime/packed_weights.h\"\n\n";
  m << "namespace {\n\nnamespace k = loopvla::kernels;\nconstexpr k::Mode kFast = k::Mode::kFast;\n\n";
  m << "constexpr int64_t kMaxSeq = " << options_.max_seq_len << ";\n";
  m << "constexpr int64_t kIterations = " << (loop_ != kNoValue ? attr_int(g_.node(loop_), "bound") : 0) << ";\n";
  m << "constexpr int64_t kArenaBytes = " << plan_.arena_bytes << ";\n";
  m << "constexpr int64_t kScratchFloats = " << std::max<int64_t>(scratch_floats_, 1) << ";\n";
  m << "constexpr int64_t kDecodedFloats = " << std::max<int64_t>(decoded_floats_, 1) << ";  // quantized weights read as floats, decoded at open\n";
  m << "constexpr int64_t kPanelScratchFloats = " << std::max<int64_t>(panel_scratch_floats_, 1) << ";  // quantized linears' dequantized panels\n";
  char hash[32];
  std::snprintf(hash, sizeof hash, "0x%016llxull", static_cast<unsigned long long>(layout_.hash));
  m << "constexpr uint64_t kLayoutHash = " << hash << ";  // of the packed weights' table below\n";
  m << "constexpr policy_recipe kDefaultRecipe = " << recipe_literal() << ";\n\n";
  m << constants_.str() << "\n";
  m << weights_struct() << "\n";
  m << "const float* floats_at(const std::byte* payload, int64_t offset) { return reinterpret_cast<const float*>(payload + offset); }\n"
       "[[maybe_unused]] const uint8_t* bytes_at(const std::byte* payload, int64_t offset) { return reinterpret_cast<const uint8_t*>(payload + offset); }\n"
       "float* f32(std::byte* arena, int64_t offset) { return reinterpret_cast<float*>(arena + offset); }\n"
       "[[maybe_unused]] int64_t* i64(std::byte* arena, int64_t offset) { return reinterpret_cast<int64_t*>(arena + offset); }\n\n";
  m << bind << "\n";
  m << "loopvla::HaltingRecipe halting_recipe(const policy_recipe& r) {\n  loopvla::HaltingRecipe out;\n"
       "  out.kind = r.kind == POLICY_RECIPE_FIXED ? loopvla::HaltingRecipe::Kind::kFixed\n"
       "             : r.kind == POLICY_RECIPE_OPTIMAL ? loopvla::HaltingRecipe::Kind::kOptimal : loopvla::HaltingRecipe::Kind::kAdaptive;\n"
       "  out.fixed_iteration = r.fixed_iteration;\n  out.theta = r.theta;\n  return out;\n}\n\n";
  m << "}  // namespace\n\n";
  m << "struct policy_handle {\n"
       "  explicit policy_handle(const char* path)\n"
       "      : file(path, kLayoutHash), arena_storage(kArenaBytes + 64), scratch(kScratchFloats), decoded(kDecodedFloats),\n"
       "        panel_scratch(kPanelScratchFloats),\n"
       "        halting(halting_recipe(kDefaultRecipe), kIterations > 0 ? kIterations : 1) {\n"
       "    const auto address = reinterpret_cast<uintptr_t>(arena_storage.data());\n"
       "    arena = arena_storage.data() + (64 - address % 64) % 64;\n"
       "    bind_weights(file.payload(), decoded.data(), panel_scratch.data(), w);\n"
       "  }\n"
       "  loopvla::PackedWeights file;\n  std::vector<std::byte> arena_storage;\n  std::byte* arena = nullptr;\n"
       "  std::vector<float> scratch;\n  std::vector<float> decoded;\n  std::vector<float> panel_scratch;\n  Weights w;\n  loopvla::HaltingState halting;\n  char error[512] = \"\";\n};\n\n";
  m << "namespace {\n\n"
       "int fail(policy_handle* h, const char* format, ...) {\n  va_list args;\n  va_start(args, format);\n"
       "  std::vsnprintf(h->error, sizeof h->error, format, args);\n  va_end(args);\n  return 1;\n}\n\n";
  m << "int forward(policy_handle* h, const policy_inputs* in, [[maybe_unused]] const loopvla::HaltingRecipe& recipe, policy_outputs* out) {\n"
       "  const int64_t S = in->seq_len;\n  const Weights& w = h->w;\n  std::byte* const arena = h->arena;\n"
       "  [[maybe_unused]] float* const scratch = h->scratch.data();\n";
  m << forward << "}\n\n}  // namespace\n\n";
  m << api();
  return m.str();
}

std::string ModelEmitter::api() const {
  std::ostringstream a;
  a << "extern \"C\" {\n\n";
  a << "policy_handle* policy_open(const char* weights_path, char* error, size_t error_size) {\n"
       "  try {\n    return new policy_handle(weights_path);\n  } catch (const std::exception& e) {\n"
       "    if (error != nullptr && error_size > 0) std::snprintf(error, error_size, \"%s\", e.what());\n    return nullptr;\n  }\n}\n\n";
  a << "int policy_step(policy_handle* h, const policy_inputs* in, const policy_recipe* recipe, policy_outputs* out) {\n"
       "  if (h == nullptr) return 1;\n"
       "  if (in == nullptr || out == nullptr) return fail(h, \"policy_step: inputs and outputs must not be null\");\n"
       "  if (in->seq_len < 1 || in->seq_len > kMaxSeq) {\n"
       "    return fail(h, \"sequence length %lld is outside 1..%lld (the bound the code was generated for)\", static_cast<long long>(in->seq_len),\n"
       "                static_cast<long long>(kMaxSeq));\n  }\n";
  for (ValueId id : inputs_) {
    a << "  if (in->" << input_field_.at(id) << " == nullptr) return fail(h, \"input '" << attr_string(g_.node(id), "name") << "' is not set\");\n";
  }
  a << "  const policy_recipe r = recipe != nullptr ? *recipe : kDefaultRecipe;\n"
       "  if (r.kind != POLICY_RECIPE_FIXED && r.kind != POLICY_RECIPE_OPTIMAL && r.kind != POLICY_RECIPE_ADAPTIVE) return fail(h, \"recipe: unknown kind\");\n"
       "  if (r.kind == POLICY_RECIPE_FIXED && (r.fixed_iteration < 1 || r.fixed_iteration > kIterations)) {\n"
       "    return fail(h, \"recipe fixed:%lld: k must be within 1..%lld\", static_cast<long long>(r.fixed_iteration), static_cast<long long>(kIterations));\n  }\n"
       "  if (r.kind == POLICY_RECIPE_ADAPTIVE && !(r.theta > 0.0 && r.theta <= 1.0)) return fail(h, \"recipe adaptive: theta must be in (0, 1]\");\n"
       "  try {\n    return forward(h, in, halting_recipe(r), out);\n  } catch (const std::exception& e) {\n    return fail(h, \"%s\", e.what());\n  }\n}\n\n";
  a << "const char* policy_last_error(const policy_handle* h) { return h != nullptr ? h->error : \"no handle\"; }\n\n"
       "void policy_close(policy_handle* h) { delete h; }\n\n";
  a << "int policy_parse_recipe(const char* text, policy_recipe* recipe, char* error, size_t error_size) {\n"
       "  try {\n    const auto r = loopvla::HaltingRecipe::parse(text != nullptr ? text : \"\", kIterations);\n"
       "    recipe->kind = r.kind == loopvla::HaltingRecipe::Kind::kFixed     ? POLICY_RECIPE_FIXED\n"
       "                   : r.kind == loopvla::HaltingRecipe::Kind::kOptimal ? POLICY_RECIPE_OPTIMAL\n"
       "                                                                     : POLICY_RECIPE_ADAPTIVE;\n"
       "    recipe->fixed_iteration = r.fixed_iteration;\n    recipe->theta = r.theta;\n    return 0;\n"
       "  } catch (const std::exception& e) {\n    if (error != nullptr && error_size > 0) std::snprintf(error, error_size, \"%s\", e.what());\n    return 1;\n  }\n}\n\n"
       "policy_recipe policy_default_recipe(void) { return kDefaultRecipe; }\n\n";
  a << "int policy_input_count(void) { return " << inputs_.size() << "; }\n\n";
  a << "policy_tensor policy_input_spec(int index) {\n  switch (index) {\n";
  for (size_t i = 0; i < inputs_.size(); ++i) {
    const Node& n = g_.node(inputs_[i]);
    a << "    case " << i << ": return {\"" << attr_string(n, "name") << "\", " << (n.type.dtype == DType::kI64 ? "POLICY_I64" : "POLICY_F32") << ", "
      << n.type.dims.size() << ", {" << int_list(n.type.dims) << "}, nullptr};\n";
  }
  a << "    default: return {nullptr, POLICY_F32, 0, {}, nullptr};\n  }\n}\n\n";
  a << "int policy_set_input(policy_inputs* in, int index, const void* data) {\n  switch (index) {\n";
  for (size_t i = 0; i < inputs_.size(); ++i) {
    const Node& n = g_.node(inputs_[i]);
    a << "    case " << i << ": in->" << input_field_.at(inputs_[i]) << " = static_cast<const " << c_type(n.type.dtype) << "*>(data); return 0;\n";
  }
  a << "    default: return 1;\n  }\n}\n\n";
  a << "int policy_output_count(void) { return " << output_field_.size() << "; }\n\n";
  a << "policy_tensor policy_output(const policy_outputs* o, int index) {\n  switch (index) {\n";
  for (size_t i = 0; i < output_field_.size(); ++i) {
    const ValueId id = g_.outputs()[i].second;
    const Node& n = g_.node(id);
    std::string shape;
    for (const auto& d : output_shape(id)) shape += (shape.empty() ? "" : ", ") + d;
    a << "    case " << i << ": return {\"" << g_.outputs()[i].first << "\", " << (n.type.dtype == DType::kI64 ? "POLICY_I64" : "POLICY_F32") << ", "
      << n.type.dims.size() << ", {" << shape << "}, " << (is_scalar(id) ? "&o->" : "o->") << output_field_[i] << "};\n";
  }
  a << "    default: return {nullptr, POLICY_F32, 0, {}, nullptr};\n  }\n}\n\n}  // extern \"C\"\n";
  return a.str();
}

}  // namespace

ModelSources emit_model(const Graph& graph, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses, const EmitOptions& options) {
  return ModelEmitter(graph, layout, uses, options).run();
}

}  // namespace loopvla::codegen
