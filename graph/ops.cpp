#include "graph/ops.h"

#include <array>
#include <cstring>
#include <optional>
#include <string>


namespace loopvla {
namespace {

constexpr uint8_t kAny = 255;  // max_operands of variadic ops

using enum AttrType;
constexpr bool kReq = true, kOpt = false;

// arena_offset: files written before the memory plan left the IR carry it; it is read by nothing.
constexpr AttrSpec kCommon[] = {{"mark", kString, kOpt}, {"arena_offset", kInt, kOpt}};
constexpr AttrSpec kNamed[] = {{"name", kString, kReq}};
constexpr AttrSpec kEps[] = {{"eps", kFloat, kReq}};
constexpr AttrSpec kShape[] = {{"shape", kInts, kReq}};
constexpr AttrSpec kRange[] = {{"start", kInt, kReq}, {"count", kInt, kReq}};
constexpr AttrSpec kRope[] = {{"theta", kFloat, kReq},           {"rope_type", kString, kReq},
                              {"factor", kFloat, kOpt},          {"low_freq_factor", kFloat, kOpt},
                              {"high_freq_factor", kFloat, kOpt}, {"original_max_positions", kFloat, kOpt},
                              {"mrope_section", kInts, kOpt},    {"mrope_interleaved", kInt, kOpt}};
// action_bidirectional: required with the structured mask (checked by the typing rule).
constexpr AttrSpec kAttention[] = {{"scale", kFloat, kReq}, {"mask", kString, kReq}, {"action_bidirectional", kInt, kOpt}};
// occurrences: "exactly" (default: the ids occur exactly `count` times) or "last" (at least that
// often; the last `count` are taken).
constexpr AttrSpec kTokenPositions[] = {{"token_ids", kInts, kReq}, {"count", kInt, kReq}, {"occurrences", kString, kOpt}};
constexpr AttrSpec kTokenTypes[] = {{"action_ids", kInts, kReq}, {"sufficiency_ids", kInts, kReq}};
constexpr AttrSpec kDequantize[] = {{"format", kString, kReq}, {"group", kInt, kOpt}};
constexpr AttrSpec kLoopIndexEncoding[] = {{"dim", kInt, kReq}, {"base", kFloat, kReq}};
// index_base: the iteration number of row 0 (fold_constants' tables count from 0); default 1.
constexpr AttrSpec kSelectRow[] = {{"index_base", kInt, kOpt}};
// The halting attributes come with the heads (attach_heads); a bare loop has only bound/carried.
constexpr AttrSpec kLoop[] = {{"bound", kInt, kReq},          {"carried", kInt, kReq},
                              {"recipe", kString, kOpt},      {"halting_index", kInt, kOpt},
                              {"action_index", kInt, kOpt},   {"sufficiency_head", kString, kOpt},
                              {"heads_use_final_norm", kInt, kOpt},
                              // the profile's knobs (passes/loop_spec.h); selection and absorption
                              // are read by the halting rule, the rest is a record of the heads
                              {"profile", kString, kOpt},     {"selection", kString, kOpt},
                              {"absorb_remaining", kInt, kOpt}, {"action_tap_layer", kInt, kOpt},
                              {"sufficiency_sigmoids", kInt, kOpt}};
constexpr AttrSpec kVisionPosEmbed[] = {{"grids", kInts, kReq}, {"merge", kInt, kReq}};
constexpr AttrSpec kVisionRope[] = {{"grids", kInts, kReq}, {"merge", kInt, kReq}, {"theta", kFloat, kReq}};
constexpr AttrSpec kSegmentAttention[] = {{"scale", kFloat, kReq}, {"segments", kInts, kReq}};
constexpr AttrSpec kLoopResult[] = {{"index", kInt, kReq}};
constexpr AttrSpec kLoopHalting[] = {{"field", kString, kReq}};

constexpr OpInfo leaf(OpKind k, std::string_view name, std::span<const AttrSpec> attrs) {
  return {.kind = k, .name = name, .min_operands = 0, .max_operands = 0, .attrs = attrs, .leaf = true};
}
constexpr OpInfo plain(OpKind k, std::string_view name, uint8_t min, uint8_t max, std::span<const AttrSpec> attrs = {}) {
  return {.kind = k, .name = name, .min_operands = min, .max_operands = max, .attrs = attrs};
}
constexpr OpInfo elementwise(OpKind k, std::string_view name, uint8_t arity) {
  return {.kind = k, .name = name, .min_operands = arity, .max_operands = arity, .elementwise = true};
}
constexpr OpInfo product(OpKind k, std::string_view name) {
  return {.kind = k, .name = name, .min_operands = 2, .max_operands = 3, .weight_operand = 1, .flops = FlopRule::kWeightProduct};
}
constexpr OpInfo structure(OpKind k, std::string_view name, uint8_t min, uint8_t max, std::span<const AttrSpec> attrs = {}) {
  return {.kind = k, .name = name, .min_operands = min, .max_operands = max, .attrs = attrs, .structure = true};
}

using K = OpKind;
// Rows in OpKind order (checked below). Operand meanings are documented at the enum.
constexpr std::array<OpInfo, static_cast<size_t>(OpKind::kCount)> kOps = {{
    leaf(K::kInput, "input", kNamed),
    leaf(K::kWeight, "weight", kNamed),
    leaf(K::kBlockArg, "block_arg", {}),
    plain(K::kEmbed, "embed", 2, 2),
    plain(K::kRmsNorm, "rms_norm", 2, 2, kEps),
    product(K::kLinear, "linear"),
    elementwise(K::kAdd, "add", 2),
    elementwise(K::kMul, "mul", 2),
    plain(K::kLayerNorm, "layer_norm", 3, 3, kEps),
    elementwise(K::kRelu, "relu", 1),
    elementwise(K::kSigmoid, "sigmoid", 1),
    elementwise(K::kSilu, "silu", 1),
    elementwise(K::kGelu, "gelu", 1),
    elementwise(K::kGeluTanh, "gelu_tanh", 1),
    {.kind = K::kReshape, .name = "reshape", .min_operands = 1, .max_operands = 1, .attrs = kShape, .view = true},
    plain(K::kRope, "rope", 2, 4, kRope),
    {.kind = K::kAttention, .name = "attention", .min_operands = 3, .max_operands = 4, .attrs = kAttention, .flops = FlopRule::kAttention},
    plain(K::kTokenPositions, "token_positions", 1, 1, kTokenPositions),
    plain(K::kTokenTypes, "token_types", 1, 1, kTokenTypes),
    plain(K::kGatherRows, "gather_rows", 2, 2),
    plain(K::kScatterRows, "scatter_rows", 3, 3),
    plain(K::kMeanRows, "mean_rows", 1, 1),
    plain(K::kSliceRows, "slice_rows", 1, 1, kRange),
    plain(K::kSliceCols, "slice_cols", 1, 1, kRange),
    product(K::kGateUpSwiglu, "gate_up_swiglu"),
    plain(K::kDequantize, "dequantize", 2, 2, kDequantize),
    plain(K::kLoopIndexEncoding, "loop_index_encoding", 1, 1, kLoopIndexEncoding),
    plain(K::kSelectRow, "select_row", 2, 2, kSelectRow),
    plain(K::kAddRmsNorm, "add_rms_norm", 3, 3, kEps),
    plain(K::kFusedNorm, "fused_norm", 1, 1),
    plain(K::kVisionPosEmbed, "vision_pos_embed", 1, 1, kVisionPosEmbed),
    plain(K::kVisionRope, "vision_rope", 1, 3, kVisionRope),
    {.kind = K::kSegmentAttention, .name = "segment_attention", .min_operands = 3, .max_operands = 3, .attrs = kSegmentAttention, .flops = FlopRule::kSegmentAttention},
    plain(K::kStack, "stack", 1, kAny),
    structure(K::kLoop, "loop", 1, kAny, kLoop),
    plain(K::kLoopResult, "loop_result", 1, 1, kLoopResult),
    plain(K::kLoopHalting, "loop_halting", 1, 1, kLoopHalting),
    structure(K::kYield, "yield", 0, kAny),
}};

constexpr bool rows_in_enum_order() {
  for (size_t i = 0; i < kOps.size(); ++i) {
    if (static_cast<size_t>(kOps[i].kind) != i) return false;
  }
  return true;
}
static_assert(rows_in_enum_order(), "kOps must hold one row per OpKind, in enum order");

const char* type_name(AttrType t) {
  switch (t) {
    case kInt: return "an integer";
    case kFloat: return "a number";
    case kString: return "a string";
    case kInts: return "a list of integers";
    case kFloats: return "a list of numbers";
  }
  return "?";
}

bool has_type(const AttrValue& v, AttrType t) {
  switch (t) {
    case kInt: return std::holds_alternative<int64_t>(v);
    case kFloat: return std::holds_alternative<double>(v) || std::holds_alternative<int64_t>(v);
    case kString: return std::holds_alternative<std::string>(v);
    // An empty list prints as [] and parses back as integers.
    case kInts: return std::holds_alternative<std::vector<int64_t>>(v);
    case kFloats:
      return std::holds_alternative<std::vector<double>>(v) ||
             (std::holds_alternative<std::vector<int64_t>>(v) && std::get<std::vector<int64_t>>(v).empty());
  }
  return false;
}

const AttrSpec* find_spec(std::span<const AttrSpec> specs, const std::string& name) {
  for (const AttrSpec& s : specs) {
    if (s.name == name) return &s;
  }
  return nullptr;
}

}  // namespace

const std::span<const AttrSpec> kCommonAttrs = kCommon;

const OpInfo& op_info(OpKind kind) { return kOps.at(static_cast<size_t>(kind)); }

std::string_view op_kind_name(OpKind kind) { return op_info(kind).name; }

std::optional<OpKind> parse_op_kind(std::string_view name) {
  for (const OpInfo& info : kOps) {
    if (info.name == name) return info.kind;
  }
  return std::nullopt;
}

std::string attribute_problem(const Node& node) {
  const OpInfo& info = op_info(node.kind);
  for (const auto& [name, value] : node.attrs) {
    const AttrSpec* spec = find_spec(info.attrs, name);
    if (spec == nullptr) spec = find_spec(kCommonAttrs, name);
    if (spec == nullptr) return "unknown attribute '" + name + "'";
    if (!has_type(value, spec->type)) return "attribute '" + name + "' must be " + type_name(spec->type);
  }
  for (const AttrSpec& spec : info.attrs) {
    if (spec.required && !node.attrs.count(std::string(spec.name))) return "lacks attribute '" + std::string(spec.name) + "'";
  }
  return "";
}

std::string vision_rope_table_key(const Node& n) {
  const double theta = attr_float(n, "theta");
  uint64_t theta_bits;
  std::memcpy(&theta_bits, &theta, sizeof theta_bits);  // exact: to_string keeps 6 decimals
  std::string key = "d" + std::to_string(n.type.dims[2]) + ".m" + std::to_string(attr_int(n, "merge")) + ".t" + std::to_string(theta_bits);
  for (int64_t v : attr_ints(n, "grids")) key += "." + std::to_string(v);
  return key;
}

}  // namespace loopvla
