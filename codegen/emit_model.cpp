#include "codegen/emit_model.h"

#include <algorithm>
#include <array>
#include <cstdio>
#include <functional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "codegen/dimension_names.h"
#include "codegen/source_text.h"
#include "graph/rewrite.h"
#include "graph/type_rules.h"
#include "interpreter/kernel_params.h"
#include "passes/memory_plan.h"
#include "runtime/error.h"
#include "runtime/halting.h"
#include "runtime/policy_model.h"

namespace loopvla::codegen {
namespace {

static_assert(policy::kArenaAlignment == kArenaAlignment, "the runtime aligns the arena as the memory plan assumes");

const char* c_type(DType t) { return t == DType::kI64 ? "int64_t" : "float"; }

std::string wrap_comment(const std::string& text, const std::string& prefix);

class ModelEmitter {
 public:
  ModelEmitter(const Graph& g, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses, const EmitOptions& options)
      : g_(g), layout_(layout), uses_(uses), options_(options), plan_(plan_memory(g, options.max_seq_len)), dims_(g), users_(g) {
    for (const PlannedBuffer& b : plan_.buffers) offset_[b.value] = b.offset;
    find_loop(g.top());
    find_sliced(g.top());
  }

  ModelSources run() {
    name_constants();
    name_inputs_and_outputs();
    Code forward;
    forward.indent = 1;
    if (pixel_values_ != kNoValue) emit_frames(forward);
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
        "S", "w", "h", "in", "out", "handle", "arena", "scratch", "ctx", "it", "iterations", "recipe", "k", "bad", "found", "and", "or", "not", "xor",
        "int", "float", "new", "delete", "default", "register", "union", "auto", "char", "const", "for", "if", "do", "while", "case", "switch",
        "return", "class", "struct", "template", "this", "true", "false", "void", "long", "short", "signed", "unsigned", "static", "extern",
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
      if (use.plain || use.bf16_rows) {
        (use.plain ? plain_ : bf16_rows_)[id] = base;  // never both (constant_uses)
        expr_[id] = "w." + base;
      }
      if (use.linear) linear_[id] = use.plain || use.bf16_rows ? unique(base + "_packed") : base;
    }
  }

  void name_inputs_and_outputs() {
    for (ValueId id : g_.top()) {
      const Node& n = g_.node(id);
      if (n.kind != OpKind::kInput) continue;
      inputs_.push_back(id);
      input_field_[id] = identifier(attr_string(n, "name"));
      expr_[id] = "in." + input_field_[id];
      if (options_.frames && attr_string(n, "name") == "pixel_values") {
        pixel_values_ = id;
        expr_[id] = "pixel_values";  // the frames preprocessed, or the caller's
      }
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

  // Values read by slice_cols: the fused q|k|v projection, whose width is named as such.
  void find_sliced(const std::vector<ValueId>& block) {
    for (ValueId id : block) {
      const Node& n = g_.node(id);
      if (n.kind == OpKind::kSliceCols) sliced_.insert(n.operands[0]);
      if (n.region) find_sliced(n.region->nodes);
    }
  }

  bool has_halting() const { return loop_ != kNoValue && g_.node(loop_).attrs.count("recipe"); }
  int64_t loop_bound() const { return loop_ != kNoValue ? attr_int(g_.node(loop_), "bound") : 0; }

  // ---- sizes as C++ expressions: S is the run-time sequence length, the rest named dimensions

  // Dimension i of `id`'s type: a head layout [rows, heads, head_dim] names its heads and head
  // size; otherwise the last dimension is a width and the others rows.
  std::string dim(ValueId id, size_t i) const {
    const Node& n = g_.node(id);
    const int64_t d = n.type.dims.at(i);
    if (d == kSeqDim) return "S";
    const ModelPart part = part_of(n.name);
    const size_t rank = n.type.dims.size();
    if (rank == 3 && i == 1) return dims_.name(d, DimRole::kHeads, part);
    if (rank == 3 && i == 2) return dims_.name(d, DimRole::kHeadDim, part);
    if (i + 1 < rank || n.type.dtype == DType::kI64) return dims_.name(d, DimRole::kRows, part);
    return dims_.name(d, sliced_.count(id) ? DimRole::kQkvColumn : DimRole::kWidth, part);
  }
  std::string product(ValueId id, size_t dims) const {
    std::string s;
    int64_t fixed = 1;
    for (size_t i = 0; i < dims; ++i) {
      const std::string d = dim(id, i);
      if (d == "1") continue;
      if (std::isdigit(static_cast<unsigned char>(d[0]))) {
        fixed *= std::stoll(d);
        continue;
      }
      s += (s.empty() ? "" : " * ") + d;
    }
    if (fixed != 1 || s.empty()) s += (s.empty() ? "" : " * ") + std::to_string(fixed);
    return s;
  }
  std::string count(ValueId id) const { return product(id, g_.node(id).type.dims.size()); }
  std::string rows(ValueId id) const { return product(id, g_.node(id).type.dims.size() - 1); }
  std::string last(ValueId id) const { return dim(id, g_.node(id).type.dims.size() - 1); }
  std::string bytes(ValueId id) const {
    const std::string size = std::string("sizeof(") + c_type(g_.node(id).type.dtype) + ")";
    return count(id) == "1" ? size : count(id) + " * " + size;
  }
  // `base + rows * step`, dropping a factor of 1.
  static std::string offset_into(const std::string& base, const std::string& rows, const std::string& step) {
    if (rows == "0") return base;
    return base + " + " + rows + (step == "1" ? "" : " * " + step);
  }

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

  // A view (passes/memory_plan.h: is_view): a pointer into its operand's bytes, no copy.
  void declare_view(ValueId id, const std::string& address, Code& c) {
    const Node& n = g_.node(id);
    const std::string name = unique(n.name.empty() ? "view" : n.name);
    c.line("const " + std::string(c_type(n.type.dtype)) + "* const " + name + " = " + address + ";  // " + type_to_string(n.type));
    expr_[id] = name;
  }

  static bool emits_nothing(OpKind kind) {
    return kind == OpKind::kInput || kind == OpKind::kWeight || kind == OpKind::kDequantize || kind == OpKind::kYield || kind == OpKind::kFusedNorm ||
           kind == OpKind::kLoopResult;
  }

  void emit_block(const std::vector<ValueId>& block, Code& c) {
    for (ValueId id : block) {
      const Node& n = g_.node(id);
      if (emits_nothing(n.kind)) continue;
      if (n.kind != OpKind::kLoop) section_comment(n, c);
      emit_op(id, c);
    }
  }

  // The part of the model a node belongs to, as the heading its section gets.
  std::string section_of(const Node& n) const {
    std::vector<std::string> parts;
    std::istringstream name(n.name);
    for (std::string part; std::getline(name, part, '.');) parts.push_back(part);
    const std::string head = parts.empty() ? "" : parts[0];
    const std::string second = parts.size() > 1 ? parts[1] : "";
    if (head == "embed") return "Embeddings: each token's row of the table";
    if (head == "place") return "Placement: learned action and sufficiency tokens replace their placeholders";
    if (head == "layers") return in_loop_ ? "Shared layer " + second + " (the loop block: the same weights every iteration)" : "Anchor layer " + second;
    if (head == "heads" && second == "action") return "Action head: the action tokens -> this iteration's action chunk";
    if (head == "heads" && second == "sufficiency") return "Sufficiency head: -> this iteration's halting score s(n)";
    if (head == "heads") return "The heads' inputs: this iteration's action and sufficiency tokens";
    if (head == "final_norm") return "Final norm: the hidden states after the loop";
    if (head == "halting" || head == "action") return "Halting: p(n), the remaining mass, the selected iteration and its action";
    return head;
  }

  // A blank line and a heading where the section a node belongs to changes.
  void section_comment(const Node& n, Code& c) {
    const std::string section = section_of(n);
    if (section == section_ || section.empty()) return;
    section_ = section;
    c.blank();
    c.line("// " + section);
  }

  void emit_op(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    const ModelPart part = part_of(n.name);
    switch (n.kind) {
      case OpKind::kEmbed: return emit_embed(id, c);
      case OpKind::kRmsNorm: {
        const std::string y = declare(id, c);
        return c.line("k::rms_norm(" + x(op[0]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[1]) + ", " + double_literal(attr_float(n, "eps")) + ", " + y + ");");
      }
      case OpKind::kLayerNorm: {
        const std::string y = declare(id, c);
        return c.line("k::layer_norm(" + x(op[0]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[1]) + ", " + x(op[2]) + ", " +
                      double_literal(attr_float(n, "eps")) + ", " + y + ");");
      }
      case OpKind::kLinear: {
        const std::string y = declare(id, c);
        note_context_scratch("k::linear_context_scratch_floats(" + std::to_string(bound_rows(id)) + ", " + std::to_string(width(op[0])) + ", threads)", n);
        return c.line("k::linear(kFast, " + x(op[0]) + ", " + rows(id) + ", " + last(op[0]) + ", " + linear_weights(op[1]) + ", " + last(id) + ", " +
                      (op.size() == 3 ? x(op[2]) : "nullptr") + ", " + y + ", ctx);");
      }
      case OpKind::kGateUpSwiglu: {
        const std::string y = declare(id, c);
        const int64_t f = g_.node(op[1]).type.dims[0] / 2;
        note_context_scratch("k::gate_up_swiglu_context_scratch_floats(" + std::to_string(bound_rows(id)) + ", " + std::to_string(width(op[0])) + ", " +
                                 std::to_string(f) + ", threads)",
                             n);
        return c.line("k::gate_up_swiglu(kFast, " + x(op[0]) + ", " + rows(id) + ", " + last(op[0]) + ", " + linear_weights(op[1]) + ", " +
                      dims_.name(f, DimRole::kWidth, part) + ", " + (op.size() == 3 ? x(op[2]) : "nullptr") + ", " + y + ", ctx);");
      }
      case OpKind::kAdd: {
        const std::string y = declare(id, c);
        if (g_.node(op[1]).type.dims == n.type.dims) return c.line("k::add(" + x(op[0]) + ", " + x(op[1]) + ", " + y + ", " + count(id) + ");");
        return c.line("k::add_repeated(" + x(op[0]) + ", " + count(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
      }
      case OpKind::kAddRmsNorm: return emit_add_rms_norm(id, c);
      case OpKind::kMul: return unary_or_binary(id, "k::mul", true, c);
      case OpKind::kRelu: return unary_or_binary(id, "k::relu", false, c);
      case OpKind::kSigmoid: return unary_or_binary(id, "k::sigmoid", false, c);
      case OpKind::kSilu: return unary_or_binary(id, "k::silu", false, c);
      case OpKind::kGelu: return unary_or_binary(id, "k::gelu", false, c);
      case OpKind::kGeluTanh: return unary_or_binary(id, "k::gelu_tanh", false, c);
      case OpKind::kReshape: return declare_view(id, x(op[0]), c);
      case OpKind::kSliceRows: return declare_view(id, offset_into(x(op[0]), std::to_string(attr_int(n, "start")), last(id)), c);
      case OpKind::kSelectRow: return emit_select_row(id, c);
      case OpKind::kRope: return emit_rope(id, c);
      case OpKind::kAttention: return emit_attention(id, c);
      case OpKind::kTokenPositions: return emit_token_positions(id, c);
      case OpKind::kTokenTypes: {
        const std::string action = constant_array(n.name + ".action_ids", attr_ints(n, "action_ids"));
        const std::string sufficiency = constant_array(n.name + ".sufficiency_ids", attr_ints(n, "sufficiency_ids"));
        const std::string y = declare(id, c);
        return c.line("k::token_types(" + x(op[0]) + ", S, " + action + ", std::size(" + action + "), " + sufficiency + ", std::size(" + sufficiency + "), " + y + ");");
      }
      case OpKind::kGatherRows: {
        const std::string y = declare(id, c);
        return c.line("k::gather_rows(" + x(op[0]) + ", " + last(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
      }
      case OpKind::kScatterRows: {
        const std::string y = declare(id, c);
        c.line("if (!k::scatter_rows(" + x(op[0]) + ", " + dim(id, 0) + ", " + last(id) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + count(op[2]) + ", " + y + ")) {");
        c.line("  return h.fail(\"" + n.name + ": a row is outside the sequence\");");
        return c.line("}");
      }
      case OpKind::kMeanRows: {
        const std::string y = declare(id, c);
        return c.line("k::mean_rows(" + x(op[0]) + ", " + dim(op[0], 0) + ", " + last(id) + ", " + y + ");");
      }
      case OpKind::kSliceCols: {
        const std::string y = declare(id, c);
        const auto column = [&](int64_t v) { return dims_.name(v, DimRole::kQkvColumn, part); };
        return c.line("k::slice_cols(" + x(op[0]) + ", " + rows(id) + ", " + last(op[0]) + ", " + column(attr_int(n, "start")) + ", " +
                      column(attr_int(n, "count")) + ", " + y + ");");
      }
      case OpKind::kLoopIndexEncoding: {
        const std::string y = declare(id, c);
        return c.line("k::loop_index_encoding(" + x(op[0]) + " + 1, " + last(id) + ", " + double_literal(attr_float(n, "base")) + ", " + y + ");");
      }
      case OpKind::kLoop: return emit_loop(id, c);
      case OpKind::kLoopHalting: return emit_loop_halting(id, c);
      case OpKind::kVisionRope: return emit_vision_rope(id, c);
      case OpKind::kSegmentAttention: return emit_segment_attention(id, c);
      case OpKind::kStack: return emit_stack(id, c);
      default: break;
    }
    throw InputError("codegen: op " + std::string(op_kind_name(n.kind)) + " ('" + n.name + "') has no generated form");
  }

  // pixel_values from the step's camera frames (runtime/preprocess, prepared at open), unless the
  // caller gives pixel_values itself.
  void emit_frames(Code& c) {
    const FrameInput& f = *options_.frames;
    c.line("// Camera frames -> pixel_values: the image processor, prepared at open for kViews x kFrameHeight x kFrameWidth");
    c.line("const float* pixel_values = in.pixel_values;");
    c.line("if (in.frames != nullptr) {");
    c.line("  if (in.pixel_values != nullptr) return h.fail(\"give frames or pixel_values, not both\");");
    c.line("  if (in.frame_height != kFrameHeight || in.frame_width != kFrameWidth) {");
    c.line("    return h.fail(\"frames are %lldx%lld (width x height) but the runtime was generated for " + std::to_string(f.views) + " view(s) of " +
           std::to_string(f.width) + "x" + std::to_string(f.height) + "\", static_cast<long long>(in.frame_width), static_cast<long long>(in.frame_height));");
    c.line("  }");
    c.line("  for (int64_t view = 0; view < kViews; ++view) {");
    c.line("    h.preprocess.run(in.frames + view * kFrameHeight * kFrameWidth * 3, h.pixels.data() + view * h.preprocess.rows() * h.preprocess.row_size());");
    c.line("  }");
    c.line("  pixel_values = h.pixels.data();");
    c.line("}");
  }

  // The tower's 2-D RoPE on angles folded at codegen (fold_vision_constants): a table read.
  void emit_vision_rope(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    if (op.size() != 3) throw std::logic_error("codegen: " + n.name + ": vision_rope's angles were not folded into tables");
    uses_vision_ = true;
    const std::string y = declare(id, c);
    c.line("k::vision_rope_apply(" + x(op[0]) + ", " + dim(id, 0) + ", " + dim(id, 1) + ", " + dim(id, 2) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + y + ");");
  }

  // Attention within each frame: the decoder's threaded kernel once per segment.
  void emit_segment_attention(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    uses_vision_ = true;
    const std::vector<int64_t>& segments = attr_ints(n, "segments");
    if (!segment_arrays_.count(segments)) segment_arrays_[segments] = constant_array("vision.segments" + std::to_string(segment_arrays_.size()), segments);
    const std::string& lengths = segment_arrays_.at(segments);
    const int64_t longest = *std::max_element(segments.begin(), segments.end());
    note_context_scratch("k::attention_context_scratch_floats(" + std::to_string(longest) + ", " + std::to_string(n.type.dims[2]) + ", threads)", n);
    const std::string y = declare(id, c);
    c.line("k::segment_attention(kFast, " + x(op[0]) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + dim(id, 1) + ", " + dim(id, 2) + ", " +
           float_literal(static_cast<float>(attr_float(n, "scale"))) + ", " + lengths + ", " + y + ", ctx);");
  }

  // Same-typed values one after another (the DeepStack feature sets).
  void emit_stack(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const std::string y = declare(id, c);
    for (size_t i = 0; i < n.operands.size(); ++i) {
      c.line("std::memcpy(" + offset_into(y, std::to_string(i), count(n.operands[i])) + ", " + x(n.operands[i]) + ", " + bytes(n.operands[i]) + ");");
    }
  }

  void emit_embed(ValueId id, Code& c) {
    const auto& op = g_.node(id).operands;
    const int64_t vocab = g_.node(op[0]).type.dims[0];
    c.line("if (int64_t bad = 0; !k::ids_in_range(" + x(op[1]) + ", " + count(op[1]) + ", " + dims_.name(vocab, DimRole::kVocab, ModelPart::kDecoder) + ", &bad)) {");
    c.line("  return h.fail(\"token id %lld at position %lld is outside the vocabulary of " + std::to_string(vocab) + "\", static_cast<long long>(" + x(op[1]) +
           "[bad]), static_cast<long long>(bad));");
    c.line("}");
    const std::string y = declare(id, c);
    const std::string kernel = bf16_rows_.count(op[0]) ? "k::embed_bf16(" : "k::embed(";  // a BF16 table stays bf16 rows
    c.line(kernel + x(op[0]) + ", " + last(id) + ", " + x(op[1]) + ", " + count(op[1]) + ", " + y + ");");
  }

  void emit_token_positions(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const std::string ids = constant_array(n.name + ".ids", attr_ints(n, "token_ids"));
    const std::string wanted = dims_.name(attr_int(n, "count"), DimRole::kRows, ModelPart::kDecoder);
    const std::string y = declare(id, c);
    const bool last = takes_last_occurrences(n);
    c.line(std::string("if (const int64_t found = k::") + (last ? "last_token_positions(" : "token_positions(") + x(n.operands[0]) + ", S, " + ids + ", std::size(" +
           ids + "), " + y + ", " + wanted + "); found " + (last ? "< " : "!= ") + wanted + ") {");
    c.line("  return h.fail(\"input_ids hold %lld tokens with id " + int_list(attr_ints(n, "token_ids")) + " (" + n.name + ") but the model needs " +
           (last ? "at least " : "exactly ") + std::to_string(attr_int(n, "count")) + "\", static_cast<long long>(found));");
    c.line("}");
  }

  // One row of a stack (the loop's per-iteration outputs, a folded table): a view. The row index
  // is 1-based unless the op says otherwise.
  void emit_select_row(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const int64_t base = n.attrs.count("index_base") ? attr_int(n, "index_base") : 1;
    const std::string& index = x(n.operands[1]);
    const std::string row = base == 0 ? index : "(" + index + " - " + std::to_string(base) + ")";
    declare_view(id, offset_into(x(n.operands[0]), row, count(id)), c);
  }

  // The residual sum and, when its fused_norm (the op's second result, a node reading it) is used,
  // the normalized rows in one pass.
  void emit_add_rms_norm(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    ValueId companion = kNoValue;
    for (ValueId user : users_.of(id)) {
      if (user != kNoValue && g_.node(user).kind == OpKind::kFusedNorm) companion = user;
    }
    const std::string sum = declare(id, c);
    if (companion == kNoValue) return c.line("k::add(" + x(op[0]) + ", " + x(op[1]) + ", " + sum + ", " + count(id) + ");");
    const std::string norm = declare(companion, c);
    c.line("k::add_rms_norm(" + x(op[0]) + ", " + x(op[1]) + ", " + rows(id) + ", " + last(id) + ", " + x(op[2]) + ", " + double_literal(attr_float(n, "eps")) +
           ", " + sum + ", " + norm + ");");
  }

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

  // A threaded kernel call's scratch at the S bound, as the C++ call that sizes it (the thread
  // count is known only at open); the first op needing each distinct size names it.
  void note_context_scratch(const std::string& call, const Node& n) {
    for (const auto& [known, by] : context_scratch_) {
      if (known == call) return;
    }
    context_scratch_.emplace_back(call, n.name);
  }

  // Rows of `id` (all but its last dimension) with S at its bound: what a kernel's scratch is sized for.
  int64_t bound_rows(ValueId id) const {
    const auto& dims = g_.node(id).type.dims;
    int64_t rows = 1;
    for (size_t i = 0; i + 1 < dims.size(); ++i) rows *= dims[i] == kSeqDim ? options_.max_seq_len : dims[i];
    return rows;
  }
  int64_t width(ValueId id) const { return g_.node(id).type.dims.back(); }

  void emit_rope(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const auto& op = n.operands;
    const int64_t head_dim = n.type.dims[2];
    const kernels::RopeParams p = rope_params_of(n, head_dim);
    const std::string params = rope_constant(p);
    note_scratch(kernels::rope_scratch_floats(options_.max_seq_len, head_dim));
    const bool tables = op.size() == 4;
    const std::string table_rows = tables ? dims_.name(g_.node(op[2]).type.dims[0], DimRole::kRopeRows, part_of(n.name)) : "0";
    const std::string y = declare(id, c);
    c.line("k::rope(" + params + ", " + x(op[0]) + ", " + x(op[1]) + ", S, " + dim(id, 1) + ", " + (tables ? x(op[2]) : "nullptr") + ", " +
           (tables ? x(op[3]) : "nullptr") + ", " + table_rows + ", scratch, " + y + ");");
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
    note_context_scratch("k::attention_context_scratch_floats(" + std::to_string(kv_bound) + ", " + std::to_string(g_.node(op[0]).type.dims[2]) + ", threads)", n);
    const std::string y = declare(id, c);
    c.line("k::attention(kFast, " + x(op[0]) + ", " + x(op[1]) + ", " + x(op[2]) + ", " + dim(op[0], 0) + ", " + dim(op[1], 0) + ", " + dim(op[0], 1) + ", " +
           dim(op[1], 1) + ", " + dim(op[0], 2) + ", " + last(id) + ", " + float_literal(static_cast<float>(attr_float(n, "scale"))) + ",");
    c.line("             " + mask + ", " + y + ", ctx);");
  }

  // The loop: the body once in C++, run up to N times; per-iteration outputs stacked as they come;
  // the halting rule (runtime/halting.h) breaks out.
  void emit_loop(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const Region& body = *n.region;
    const size_t carried = n.operands.size();
    const int64_t bound = attr_int(n, "bound");
    c.blank();
    c.line("// The loop: the shared block, up to kIterations = " + std::to_string(bound) + " times" +
           (has_halting() ? "; the halting rule decides when to stop" : ""));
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
    if (has_halting()) c.line("h.halting.reset(recipe);");
    c.line("int64_t iterations = 0;");
    c.line("for (int64_t it = 0; it < kIterations; ++it) {");
    c.indent++;
    in_loop_ = true;
    section_.clear();
    emit_block(body.nodes, c);
    emit_loop_end(n, results, c);
    in_loop_ = false;
    c.indent--;
    c.line("}");
    if (has_halting()) c.line("h.halting.finish();");
    for (size_t i = 0; i < carried; ++i) {
      const auto r = results.find(static_cast<int64_t>(i));
      if (r != results.end()) c.line("std::memcpy(" + r->second + ", " + x(body.args[i]) + ", " + bytes(body.args[i]) + ");");
    }
    section_.clear();
  }

  // An iteration's end: its outputs onto their stacks, the carried state for the next, the halting rule.
  void emit_loop_end(const Node& loop, const std::map<int64_t, std::string>& results, Code& c) {
    const Region& body = *loop.region;
    const size_t carried = loop.operands.size();
    const Node& yield = g_.node(body.nodes.back());
    c.blank();
    c.line("// This iteration's outputs, then the carried state for the next");
    for (size_t e = carried; e < yield.operands.size(); ++e) {
      const auto r = results.find(static_cast<int64_t>(e));
      if (r == results.end()) continue;
      c.line("std::memcpy(" + offset_into(r->second, "it", count(yield.operands[e])) + ", " + x(yield.operands[e]) + ", " + bytes(yield.operands[e]) + ");");
    }
    for (size_t i = 0; i < carried; ++i) c.line("std::memcpy(" + x(body.args[i]) + ", " + x(yield.operands[i]) + ", " + bytes(body.args[i]) + ");");
    c.line("iterations = it + 1;");
    if (has_halting()) {
      c.line("h.halting.push(" + x(yield.operands[static_cast<size_t>(attr_int(loop, "halting_index"))]) + "[0]);");
      c.line("if (h.halting.should_stop()) break;");
    }
  }

  void emit_loop_halting(ValueId id, Code& c) {
    const Node& n = g_.node(id);
    const std::string& field = attr_string(n, "field");
    if (field == "selected_iteration" || field == "iterations_run") {
      const std::string name = unique(n.name);
      c.line("const int64_t " + name + " = " + (field == "selected_iteration" ? "h.halting.selected()" : "h.halting.iterations()") + ";");
      expr_[id] = name;
      scalar_[id] = true;
      return;
    }
    const std::string y = declare(id, c);
    const std::string source = field == "p" ? "h.halting.p()" : "h.halting.remaining()";
    c.line("for (size_t i = 0; i < " + source + ".size(); ++i) " + y + "[i] = static_cast<float>(" + source + "[i]);");
  }

  // ---- outputs and their run-time shapes

  // The shape of output `id`: sizes, or the runtime's markers for sizes known after the step.
  std::vector<std::string> output_dims(ValueId id) const {
    const Node& n = g_.node(id);
    std::vector<std::string> dims;
    for (int64_t d : n.type.dims) dims.push_back(d == kSeqDim ? "kSeqLenDim" : std::to_string(d));
    const bool stacked = n.kind == OpKind::kLoopResult && attr_int(n, "index") >= static_cast<int64_t>(g_.node(n.operands[0]).operands.size());
    if (stacked || (n.kind == OpKind::kLoopHalting && attr_string(n, "field") == "p")) dims[0] = "kIterationsDim";
    if (n.kind == OpKind::kLoopHalting && attr_string(n, "field") == "remaining") dims[0] = "kIterationsPlusOneDim";
    return dims;
  }

  bool is_scalar(ValueId id) const { return scalar_.count(id) > 0; }

  void emit_outputs(Code& c) {
    c.blank();
    c.line("out.shape_seq_len = S;");
    c.line(loop_ != kNoValue ? "out.shape_iterations = iterations;" : "out.shape_iterations = 0;");
    for (size_t i = 0; i < g_.outputs().size(); ++i) {
      const ValueId id = g_.outputs()[i].second;
      if (g_.node(id).kind == OpKind::kWeight || g_.node(id).kind == OpKind::kInput) {
        throw InputError("codegen: output '" + g_.outputs()[i].first + "' is a constant or an input; generated runtimes output computed values");
      }
      c.line("out." + output_field_[i] + " = " + x(id) + ";");
    }
    c.line("return 0;");
  }

  std::string output_decl(size_t i) const {
    const ValueId id = g_.outputs()[i].second;
    const Node& n = g_.node(id);
    static const std::map<std::string, std::string> readable = {
        {"kSeqLenDim", "seq_len"}, {"kIterationsDim", "iterations"}, {"kIterationsPlusOneDim", "iterations + 1"}};
    std::string shape;
    for (const auto& d : output_dims(id)) shape += (shape.empty() ? "" : ", ") + (readable.count(d) ? readable.at(d) : d);
    if (is_scalar(id)) return "  int64_t " + output_field_[i] + ";  /* " + g_.outputs()[i].first + ": i64[] */";
    return "  const " + std::string(c_type(n.type.dtype)) + "* " + output_field_[i] + ";  /* " + g_.outputs()[i].first + ": " +
           std::string(dtype_name(n.type.dtype)) + "[" + shape + "] */";
  }

  std::string policy_header() const;
  std::string placeholder_macros() const;
  std::string frame_constants() const;
  std::string frame_macros() const;
  std::string model_source(const std::string& forward);
  std::string tensor_tables() const;
  std::string model_info() const;
  std::string field_switches() const;
  std::string weights_struct() const;
  std::string bind_weights();
  std::string context_scratch_function() const;
  std::string summary() const;
  std::string recipe_literal() const;
  std::string selection_literal() const;

  const Graph& g_;
  const WeightsLayout& layout_;
  const std::map<ValueId, ConstantUse>& uses_;
  EmitOptions options_;
  MemoryPlan plan_;
  DimensionNames dims_;
  Users users_;  // who reads each value (an add_rms_norm's fused_norm, for one)
  std::map<ValueId, int64_t> offset_;
  std::map<ValueId, std::string> expr_, plain_, bf16_rows_, linear_, input_field_;
  std::map<ValueId, bool> scalar_;
  std::set<ValueId> sliced_;
  std::vector<ValueId> inputs_;
  std::vector<std::string> output_field_;
  std::set<std::string> used_;
  std::map<std::string, std::string> rope_constants_;
  std::map<std::vector<int64_t>, std::string> segment_arrays_;  // one array per distinct frame lengths
  std::ostringstream constants_;
  std::string section_;
  bool in_loop_ = false;
  bool uses_vision_ = false;  // model.cpp includes the vision kernels
  int64_t scratch_floats_ = 0;
  int64_t decoded_floats_ = 0;
  std::vector<std::pair<std::string, std::string>> context_scratch_;  // sizing call, the first op it is for
  ValueId loop_ = kNoValue;
  ValueId pixel_values_ = kNoValue;  // with frames: the input they are preprocessed into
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

std::string ModelEmitter::selection_literal() const {
  const HaltingSelection s = has_halting() ? loop_selection(g_.node(loop_)) : HaltingSelection{};
  return std::string("{HaltingSelection::Rule::") + (s.rule == HaltingSelection::Rule::kLast ? "kLast" : "kArgmax") + ", " +
         (s.absorb_remaining ? "true" : "false") + "}";
}

// The frames' size and the image processor's parameters (preprocessor_config.json), as constants.
std::string ModelEmitter::frame_constants() const {
  const FrameInput& f = *options_.frames;
  const PreprocessorConfig& p = f.config;
  std::ostringstream out;
  out << "constexpr int64_t kViews = " << f.views << ";  // camera frames per step\n"
      << "constexpr int64_t kFrameHeight = " << f.height << ";\nconstexpr int64_t kFrameWidth = " << f.width << ";\n";
  const auto floats = [](const std::array<float, 3>& v) { return float_literal(v[0]) + ", " + float_literal(v[1]) + ", " + float_literal(v[2]); };
  out << "// The image processor the model was converted with (preprocessor_config.json).\n"
      << "PreprocessorConfig preprocessor_config() {\n  PreprocessorConfig c;\n"
      << "  c.min_pixels = " << p.min_pixels << ";\n  c.max_pixels = " << p.max_pixels << ";\n"
      << "  c.patch_size = " << p.patch_size << ";\n  c.merge_size = " << p.merge_size << ";\n  c.temporal_patch_size = " << p.temporal_patch_size << ";\n"
      << "  c.image_mean = {" << floats(p.image_mean) << "};\n  c.image_std = {" << floats(p.image_std) << "};\n"
      << "  c.rescale_factor = " << double_literal(p.rescale_factor) << ";\n"
      << "  c.do_resize = " << (p.do_resize ? "true" : "false") << ";\n  c.do_rescale = " << (p.do_rescale ? "true" : "false")
      << ";\n  c.do_normalize = " << (p.do_normalize ? "true" : "false") << ";\n  return c;\n}\n";
  return out.str();
}

// policy.h's description of the frames input.
std::string ModelEmitter::frame_macros() const {
  const FrameInput& f = *options_.frames;
  std::ostringstream out;
  out << "#define POLICY_VIEWS " << f.views << "  /* camera frames per step: frames [views, height, width, 3] RGB uint8 */\n"
      << "#define POLICY_FRAME_HEIGHT " << f.height << "\n#define POLICY_FRAME_WIDTH " << f.width << "\n";
  return out.str();
}

std::string ModelEmitter::recipe_literal() const {
  const char* kinds[] = {"POLICY_RECIPE_FIXED", "POLICY_RECIPE_OPTIMAL", "POLICY_RECIPE_ADAPTIVE", "POLICY_RECIPE_REMAINING"};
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

// policy.h: the model's constants and the fields of its inputs and outputs; the functions are
// the runtime's (runtime/policy_api.h), the same for every model.
std::string ModelEmitter::policy_header() const {
  std::ostringstream h;
  h << "/* Generated by `loopvla codegen` from " << options_.source << ". Do not edit: regenerate instead.\n";
  h << wrap_comment(summary(), " *");
  h << " *\n * This model's half of the C API: its sizes and the fields of its inputs and outputs. The\n"
       " * functions (policy_open, policy_step, policy_close, ...) are declared in runtime/policy_api.h,\n"
       " * the same for every model.\n */\n";
  h << "#ifndef LOOPVLA_POLICY_H\n#define LOOPVLA_POLICY_H\n\n#include \"runtime/policy_api.h\"\n\n";
  const auto attr_or = [&](const char* key, int64_t fallback) {
    const auto it = g_.attrs().find(key);
    return it == g_.attrs().end() ? fallback : std::get<int64_t>(it->second);
  };
  h << "#define POLICY_MAX_SEQ_LEN " << options_.max_seq_len << "  /* S bound */\n";
  h << "#define POLICY_MAX_ITERATIONS " << loop_bound() << "  /* N: the loop's bound (0: no loop) */\n";
  h << "#define POLICY_IMAGE_TOKEN_ID " << attr_or("image_token_id", -1) << "  /* M-RoPE image placeholder id (-1: none) */\n";
  // The same default as complete_inputs (importer/model_loader.cpp), so both compute the same ids.
  h << "#define POLICY_SPATIAL_MERGE " << std::max<int64_t>(1, attr_or("spatial_merge_size", 2)) << "\n";
  h << placeholder_macros();
  if (!image_grids_of(g_).empty()) {
    h << "#define POLICY_IMAGE_GRIDS {" << int_list(image_grids_of(g_)) << "}  /* image_grid_thw the vision tower was built for: (t, h, w) per image */\n";
  }
  if (pixel_values_ != kNoValue) h << frame_macros();
  h << options_.extra_macros;
  h << "\n";
  h << "/* One control step's inputs; S = seq_len. */\nstruct policy_inputs {\n  int64_t seq_len;\n";
  for (ValueId id : inputs_) {
    const Node& n = g_.node(id);
    h << "  const " << c_type(n.type.dtype) << "* " << input_field_.at(id) << ";  /* " << type_to_string(n.type) << (id == pixel_values_ ? ", or NULL with frames" : "")
      << " */\n";
  }
  if (pixel_values_ != kNoValue) {
    const FrameInput& f = *options_.frames;
    h << "  const uint8_t* frames;  /* u8[" << f.views << ", " << f.height << ", " << f.width << ", 3]: RGB camera frames, or NULL with pixel_values */\n"
      << "  int64_t frame_height, frame_width;  /* the frames' size: POLICY_FRAME_HEIGHT, POLICY_FRAME_WIDTH */\n";
  }
  h << "};\n\n";
  h << "/* A step's outputs: pointers into the handle, valid until the next step or policy_close. */\nstruct policy_outputs {\n";
  h << "  int64_t shape_seq_len;     /* S of the step */\n  int64_t shape_iterations;  /* iterations the loop ran */\n";
  for (size_t i = 0; i < output_field_.size(); ++i) h << output_decl(i) << "\n";
  h << "};\n\n#endif\n";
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
    Type as_f32 = n.type;  // the file holds float constants as f32, but for BF16 embedding tables and bf16 panels
    as_f32.dtype = DType::kF32;
    if (use.plain) out << "  const float* " << plain_.at(id) << " = nullptr;  // " << type_to_string(as_f32) << " " << source << (quantized ? " (decoded at open)" : "") << "\n";
    if (use.bf16_rows) out << "  const uint16_t* " << bf16_rows_.at(id) << " = nullptr;  // " << type_to_string(n.type) << " " << source << ", bf16 rows for k::embed_bf16\n";
    if (use.linear) {
      const std::string how = quantized ? ", " + attr_string(n, "format") + " panels for k::linear" : use.bf16 ? ", bf16 panels for k::linear" : ", packed for k::linear";
      if (use.bf16) as_f32.dtype = DType::kBF16;
      out << "  k::LinearWeights " << linear_.at(id) << ";  // " << type_to_string(as_f32) << " " << source << how << "\n";
    }
  }
  out << "};\n";
  return out.str();
}

std::string ModelEmitter::bind_weights() {
  std::ostringstream out;
  out << "void bind_weights(const std::byte* payload, [[maybe_unused]] float* decoded, Weights& w) {\n";
  for (const auto& [id, use] : uses_) {
    const Node& n = g_.node(id);
    if (n.kind == OpKind::kWeight) {
      const std::string& name = attr_string(n, "name");
      if (use.plain) out << "  w." << plain_.at(id) << " = floats_at(payload, " << layout_.find(name, Layout::kFloats).offset << ");\n";
      if (use.bf16_rows) out << "  w." << bf16_rows_.at(id) << " = bf16_at(payload, " << layout_.find(name, Layout::kBf16Rows).offset << ");\n";
      if (use.linear && use.bf16) out << "  w." << linear_.at(id) << ".bf16 = bf16_at(payload, " << layout_.find(name, Layout::kBf16Linear).offset << ");\n";
      if (use.linear && !use.bf16) out << "  w." << linear_.at(id) << ".packed = floats_at(payload, " << layout_.find(name, Layout::kLinear).offset << ");\n";
      continue;
    }
    const std::string& payload_name = attr_string(g_.node(n.operands[0]), "name");
    const std::string& scale_name = attr_string(g_.node(n.operands[1]), "name");
    if (use.linear) {
      const PackedEntry& codes = layout_.find(payload_name, Layout::kQuantizedCodes);
      out << "  w." << linear_.at(id) << ".quantized = {bytes_at(payload, " << codes.offset << "), floats_at(payload, "
          << layout_.find(scale_name, Layout::kQuantizedScales).offset << "), " << codes.quantized.bits << ", " << codes.quantized.group
          << ", nullptr};  // " << n.name << ": dequantized a block of panels at a time, into the context's scratch\n";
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

// The threaded kernels' scratch for a pool of `threads`: the largest *_context_scratch_floats of
// the forward pass's calls at the S bound, asked of the runtime's own sizing functions so that
// the code and the kernels it is compiled with agree.
std::string ModelEmitter::context_scratch_function() const {
  std::ostringstream f;
  f << "// The threaded kernels' scratch at S = kMaxSeq for a pool of `threads` (policy_open sizes it once).\n"
    << "int64_t context_scratch_floats([[maybe_unused]] int threads) {\n";
  if (context_scratch_.empty()) return f.str() + "  return 0;\n}\n";
  f << "  return std::max<int64_t>({\n";
  for (const auto& [call, op] : context_scratch_) f << "      " << call << ",  // " << op << "\n";
  f << "  });\n}\n";
  return f.str();
}

// The inputs' and outputs' names, dtypes and shapes, for the C API's tensor-spec queries.
std::string ModelEmitter::tensor_tables() const {
  const auto spec = [&](const std::string& name, ValueId id, const std::vector<std::string>& dims) {
    std::string shape;
    for (const auto& d : dims) shape += (shape.empty() ? "" : ", ") + d;
    return "    {\"" + name + "\", " + (g_.node(id).type.dtype == DType::kI64 ? "POLICY_I64" : "POLICY_F32") + ", " + std::to_string(dims.size()) + ", {" +
           shape + "}},\n";
  };
  std::ostringstream t;
  t << "constexpr TensorSpec kInputs[] = {\n";
  for (ValueId id : inputs_) {
    std::vector<std::string> dims;
    for (int64_t d : g_.node(id).type.dims) dims.push_back(d == kSeqDim ? "kSeqLenDim" : std::to_string(d));
    t << spec(attr_string(g_.node(id), "name"), id, dims);
  }
  if (pixel_values_ != kNoValue) {
    const FrameInput& f = *options_.frames;
    t << "    {\"frames\", POLICY_U8, 4, {" << f.views << ", " << f.height << ", " << f.width << ", 3}},\n";
  }
  t << "};\n";
  if (pixel_values_ != kNoValue) {  // frames and pixel_values: either one
    const auto at = std::find(inputs_.begin(), inputs_.end(), pixel_values_) - inputs_.begin();
    t << "constexpr int kAlternatives[] = {";
    for (size_t i = 0; i < inputs_.size(); ++i) t << (static_cast<long>(i) == at ? std::to_string(inputs_.size()) : "-1") << ", ";
    t << at << "};  // per input: the one that may be given instead (-1: none)\n";
  }
  t << "constexpr TensorSpec kOutputs[] = {\n";
  for (const auto& [name, id] : g_.outputs()) t << spec(name, id, output_dims(id));
  t << "};\n";
  return t.str();
}

std::string ModelEmitter::model_info() const {
  std::ostringstream m;
  m << "const ModelInfo kModel = {\n"
    << "    .max_seq_len = kMaxSeq,\n"
    << "    .iterations = kIterations,\n"
    << "    .default_recipe = " << recipe_literal() << ",\n"
    << "    .selection = " << selection_literal() << ",\n";
  char hash[32];
  std::snprintf(hash, sizeof hash, "0x%016llxull", static_cast<unsigned long long>(layout_.hash));
  m << "    .layout_hash = " << hash << ",  // of the packed weights' table bind_weights reads\n"
    << "    .arena_bytes = " << plan_.arena_bytes << ",  // the memory plan at S = kMaxSeq\n"
    << "    .scratch_floats = " << scratch_floats_ << ",  // single-threaded kernels\n"
    << "    .context_scratch_floats = context_scratch_floats,  // threaded kernels, for the pool made at open\n"
    << "    .decoded_floats = " << decoded_floats_ << ",  // quantized weights read as floats, decoded at open\n"
    << "    .inputs = kInputs,\n"
    << (pixel_values_ != kNoValue ? "    .alternatives = kAlternatives,  // frames or pixel_values\n" : "    .alternatives = {},  // every input is required\n")
    << "    .outputs = kOutputs,\n"
    << "};\n";
  return m.str();
}

// The fields of policy_inputs and policy_outputs by index, for the C API's generic queries.
std::string ModelEmitter::field_switches() const {
  std::ostringstream a;
  a << "const void* input_data(const policy_inputs& in, int index) {\n  switch (index) {\n";
  for (size_t i = 0; i < inputs_.size(); ++i) a << "    case " << i << ": return in." << input_field_.at(inputs_[i]) << ";\n";
  if (pixel_values_ != kNoValue) a << "    case " << inputs_.size() << ": return in.frames;\n";
  a << "    default: return nullptr;\n  }\n}\n\n";
  a << "void set_input(policy_inputs& in, int index, const void* data) {\n  switch (index) {\n";
  for (size_t i = 0; i < inputs_.size(); ++i) {
    a << "    case " << i << ": in." << input_field_.at(inputs_[i]) << " = static_cast<const " << c_type(g_.node(inputs_[i]).type.dtype) << "*>(data); return;\n";
  }
  if (pixel_values_ != kNoValue) a << "    case " << inputs_.size() << ": in.frames = static_cast<const uint8_t*>(data); return;\n";
  a << "    default: return;\n  }\n}\n\n";
  a << "const void* output_data(const policy_outputs& out, int index) {\n  switch (index) {\n";
  for (size_t i = 0; i < output_field_.size(); ++i) {
    a << "    case " << i << ": return " << (is_scalar(g_.outputs()[i].second) ? "&out." : "out.") << output_field_[i] << ";\n";
  }
  a << "    default: return nullptr;\n  }\n}\n";
  return a.str();
}

std::string ModelEmitter::model_source(const std::string& forward) {
  const std::string bind = bind_weights();
  std::ostringstream m;
  m << "// Generated by `loopvla codegen` from " << options_.source << ". Do not edit: regenerate instead.\n";
  m << wrap_comment(summary(), "//");
  m << "//\n// The forward pass calls the runtime kernels (runtime/kernels.h) on buffers of one arena whose\n"
       "// offsets come from the memory plan; the loop below is the IR's loop, its break the halting rule\n"
       "// (runtime/halting.h). The C API around it is runtime/policy_api.cpp. Outputs are bit-identical to\n"
       "// `loopvla run` on the same model file.\n";
  m << "#include <algorithm>\n#include <cstring>\n#include <iterator>\n#include <memory>\n#include <vector>\n\n"
       "#include \"policy.h\"\n#include \"runtime/kernels.h\"\n#include \"runtime/policy_model.h\"\n";
  if (pixel_values_ != kNoValue) m << "#include \"runtime/preprocess/image_preprocess.h\"\n";
  if (uses_vision_) m << "#include \"runtime/vision_kernels.h\"\n";
  m << "\n";
  m << "namespace loopvla::policy {\nnamespace {\n\nnamespace k = kernels;\n"
       "[[maybe_unused]] constexpr k::Mode kFast = k::Mode::kFast;  // generated code never runs the reference kernels\n\n";
  m << "constexpr int64_t kMaxSeq = " << options_.max_seq_len << ";  // S bound\n";
  m << "constexpr int64_t kIterations = " << loop_bound() << ";  // N: the loop's bound\n";
  m << dims_.declarations() << "\n";
  if (pixel_values_ != kNoValue) m << frame_constants() << "\n";
  m << constants_.str() << "\n";
  m << tensor_tables() << "\n";
  m << weights_struct() << "\n";
  m << "const float* floats_at(const std::byte* payload, int64_t offset) { return reinterpret_cast<const float*>(payload + offset); }\n"
       "[[maybe_unused]] const uint8_t* bytes_at(const std::byte* payload, int64_t offset) { return reinterpret_cast<const uint8_t*>(payload + offset); }\n"
       "[[maybe_unused]] const uint16_t* bf16_at(const std::byte* payload, int64_t offset) { return reinterpret_cast<const uint16_t*>(payload + offset); }\n"
       "float* f32(std::byte* arena, int64_t offset) { return reinterpret_cast<float*>(arena + offset); }\n"
       "[[maybe_unused]] int64_t* i64(std::byte* arena, int64_t offset) { return reinterpret_cast<int64_t*>(arena + offset); }\n\n";
  m << bind << "\n";
  m << context_scratch_function() << "\n";
  m << "// An open model: the runtime's buffers and thread pool (policy_handle) and this model's weights in\n"
       "// the mapped file.\n"
       "struct Model final : policy_handle {\n";
  if (pixel_values_ == kNoValue) {
    m << "  Model(const char* weights_path, int threads) : policy_handle(weights_path, threads, kModel) { bind_weights(file.payload(), decoded.data(), w); }\n"
         "  Weights w;\n};\n\n";
  } else {
    m << "  Model(const char* weights_path, int threads)\n"
         "      : policy_handle(weights_path, threads, kModel), preprocess(preprocessor_config(), kFrameHeight, kFrameWidth),\n"
         "        pixels(static_cast<size_t>(kViews * preprocess.rows() * preprocess.row_size())) {\n"
         "    bind_weights(file.payload(), decoded.data(), w);\n  }\n"
         "  Weights w;\n"
         "  FramePreprocessor preprocess;  // one view at a time: filters and buffers made here, so a step allocates nothing\n"
         "  std::vector<float> pixels;     // the views' pixel_values, in the order of the tower's grids\n};\n\n";
  }
  m << "}  // namespace\n\n";
  m << model_info() << "\n";
  m << "std::unique_ptr<policy_handle> open_model(const char* weights_path, int threads) { return std::make_unique<Model>(weights_path, threads); }\n\n";
  m << "int forward(policy_handle& handle, const policy_inputs& in, [[maybe_unused]] const HaltingRecipe& recipe, policy_outputs& out) {\n"
       "  Model& h = static_cast<Model&>(handle);\n  const Weights& w = h.w;\n  const int64_t S = in.seq_len;\n  std::byte* const arena = h.arena;\n"
       "  [[maybe_unused]] float* const scratch = h.scratch;\n"
       "  [[maybe_unused]] const k::ExecContext& ctx = h.context;  // the handle's pool and scratch: the threaded kernels\n";
  m << forward << "}\n\n";
  m << field_switches() << "\n}  // namespace loopvla::policy\n";
  return m.str();
}

}  // namespace

ModelSources emit_model(const Graph& graph, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses, const EmitOptions& options) {
  return ModelEmitter(graph, layout, uses, options).run();
}

}  // namespace loopvla::codegen
