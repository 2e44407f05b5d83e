#include "graph/type_rules.h"

#include <algorithm>
#include <cmath>

#include "graph/ops.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

[[noreturn]] void fail(const Node& node, const std::string& what) {
  throw InputError("graph: " + std::string(op_kind_name(node.kind)) + " '" + node.name + "': " + what);
}

const Type& operand_type(const Graph& g, const Node& node, size_t i) {
  if (i >= node.operands.size()) fail(node, "missing operand " + std::to_string(i));
  const ValueId id = node.operands[i];
  if (id < 0 || static_cast<size_t>(id) >= g.arena_size()) fail(node, "operand " + std::to_string(i) + " is not a value");
  return g.node(id).type;
}

// The arity the op table declares (255: any number from the minimum on).
void expect_operands(const Node& node) {
  const OpInfo& info = op_info(node.kind);
  const size_t min = info.min_operands, max = info.max_operands, n = node.operands.size();
  if (n >= min && n <= max) return;
  const std::string range = max == 255 ? "at least " + std::to_string(min) : min == max ? std::to_string(min) : std::to_string(min) + ".." + std::to_string(max);
  fail(node, "takes " + range + " operands, has " + std::to_string(n));
}

void expect_f32(const Node& node, const Type& t, const char* what) {
  if (t.dtype != DType::kF32) fail(node, std::string(what) + " must be f32, is " + type_to_string(t));
}

void expect_float(const Node& node, const Type& t, const char* what) {
  if (!is_float_dtype(t.dtype)) fail(node, std::string(what) + " must be floating point, is " + type_to_string(t));
}

// Element count as (fixed product, number of S dims): S is symbolic, so counts compare by both.
// Dims come from untrusted text too: products are overflow-checked (-1 stands for overflow).
std::pair<int64_t, int> symbolic_count(const std::vector<int64_t>& dims) {
  int64_t fixed = 1;
  int seq = 0;
  for (int64_t d : dims) {
    if (d == kSeqDim) ++seq;
    else if (__builtin_mul_overflow(fixed, d, &fixed)) return {-1, seq};
  }
  return {fixed, seq};
}

Type with_last_dim(Type t, int64_t last) {
  t.dims.back() = last;
  return t;
}

Type infer_linear(const Graph& g, const Node& node) {
  const Type& x = operand_type(g, node, 0);
  const Type& w = operand_type(g, node, 1);
  expect_f32(node, x, "input");
  expect_float(node, w, "weight");
  if (x.rank() < 1 || w.rank() != 2 || w.dims[1] != x.dims.back()) {
    fail(node, "input " + type_to_string(x) + " does not match weight " + type_to_string(w) + " (expects [..., K] and [N, K])");
  }
  if (node.operands.size() == 3) {
    const Type& b = operand_type(g, node, 2);
    expect_float(node, b, "bias");
    if (b.dims != std::vector<int64_t>{w.dims[0]}) fail(node, "bias " + type_to_string(b) + " must be [" + std::to_string(w.dims[0]) + "]");
  }
  return with_last_dim(x, w.dims[0]);
}

Type infer_rope(const Graph& g, const Node& node) {
  if (node.operands.size() == 3) fail(node, "takes both cos and sin tables or neither");
  if (node.operands.size() == 4) {
    const int64_t pairs = operand_type(g, node, 0).dims.back() / 2;
    for (size_t i = 2; i < 4; ++i) {
      const Type& t = operand_type(g, node, i);
      if (t.dtype != DType::kF32 || t.rank() != 2 || t.dims[1] != pairs) fail(node, "tables must be f32[positions, head_dim/2]");
    }
  }
  const Type& x = operand_type(g, node, 0);
  const Type& pos = operand_type(g, node, 1);
  expect_f32(node, x, "input");
  if (x.rank() != 3 || x.dims[2] % 2 != 0) fail(node, "input must be [S, heads, even head_dim], is " + type_to_string(x));
  if (pos.dtype != DType::kI64) fail(node, "positions must be i64");
  const bool multi = node.attrs.count("mrope_section") != 0;
  const std::vector<int64_t> want = multi ? std::vector<int64_t>{3, x.dims[0]} : std::vector<int64_t>{x.dims[0]};
  if (pos.dims != want) fail(node, "positions " + type_to_string(pos) + " must be " + type_to_string({DType::kI64, want}));
  if (!(attr_float(node, "theta") > 0)) fail(node, "theta must be positive");
  if (multi) {
    int64_t total = 0;
    for (int64_t s : attr_ints(node, "mrope_section")) total += s;
    if (attr_ints(node, "mrope_section").size() != 3 || total != x.dims[2] / 2) fail(node, "mrope_section must be three sizes summing to head_dim/2");
  }
  return x;
}

Type infer_attention(const Graph& g, const Node& node) {
  const Type& q = operand_type(g, node, 0);
  const Type& k = operand_type(g, node, 1);
  const Type& v = operand_type(g, node, 2);
  for (const Type* t : {&q, &k, &v}) {
    expect_f32(node, *t, "q, k and v");
    if (t->rank() != 3) fail(node, "q, k, v must be [S, heads, head_dim]");
  }
  if (k.dims[2] != q.dims[2] || v.dims[0] != k.dims[0] || v.dims[1] != k.dims[1]) {
    fail(node, "k " + type_to_string(k) + " / v " + type_to_string(v) + " do not match q " + type_to_string(q));
  }
  if (q.dims[1] % k.dims[1] != 0) fail(node, "query heads " + std::to_string(q.dims[1]) + " not a multiple of kv heads " + std::to_string(k.dims[1]));
  const std::string& mask = attr_string(node, "mask");
  if (mask != "causal" && mask != "none" && mask != "structured") fail(node, "mask '" + mask + "' is not causal, structured or none");
  if (mask != "none" && k.dims[0] != q.dims[0]) fail(node, "a " + mask + " mask needs queries and keys of one sequence");
  if ((mask == "structured") != (node.operands.size() == 4)) fail(node, "the structured mask (and only it) takes token_types as operand 3");
  if (mask == "structured") {
    const Type& types = operand_type(g, node, 3);
    if (types != Type{DType::kI64, {q.dims[0]}}) fail(node, "token_types must be i64[" + std::to_string(q.dims[0]) + "]");
    attr_int(node, "action_bidirectional");
  }
  attr_float(node, "scale");
  return {DType::kF32, {q.dims[0], q.dims[1], v.dims[2]}};
}

// (ids) -> positions or roles of LoopVLA's special tokens.
Type infer_token_op(const Graph& g, const Node& node) {
  const Type& ids = operand_type(g, node, 0);
  if (ids.dtype != DType::kI64 || ids.rank() != 1) fail(node, "ids must be i64[S]");
  if (node.kind == OpKind::kTokenTypes) {
    attr_ints(node, "action_ids");
    attr_ints(node, "sufficiency_ids");
    return ids;
  }
  if (attr_ints(node, "token_ids").empty()) fail(node, "token_ids must not be empty");
  const int64_t count = attr_int(node, "count");
  if (count < 1) fail(node, "count must be at least 1");
  return {DType::kI64, {count}};
}

Type infer_rows_op(const Graph& g, const Node& node) {
  const bool scatter = node.kind == OpKind::kScatterRows;
  const Type& x = operand_type(g, node, 0);
  const Type& rows = operand_type(g, node, scatter ? 2 : 1);
  expect_f32(node, x, "input");
  if (x.rank() != 2) fail(node, "input must be [S, H]");
  if (rows.dtype != DType::kI64 || rows.rank() != 1) fail(node, "row indices must be i64[K]");
  const Type gathered{DType::kF32, {rows.dims[0], x.dims[1]}};
  if (!scatter) return gathered;
  if (operand_type(g, node, 1) != gathered) fail(node, "values must be " + type_to_string(gathered));
  return x;
}

Type infer_reshape(const Graph& g, const Node& node) {
  const Type& x = operand_type(g, node, 0);
  expect_f32(node, x, "input");
  const auto& shape = attr_ints(node, "shape");
  for (int64_t d : shape) {
    if (d < 1 && d != kSeqDim) fail(node, "shape entries must be positive or S");
  }
  if (symbolic_count(shape).first < 0 || symbolic_count(shape) != symbolic_count(x.dims)) fail(node, "cannot reshape " + type_to_string(x) + " to " + type_to_string({DType::kF32, shape}));
  return {DType::kF32, shape};
}

// The halting score the recipe reads must be a per-iteration scalar yielded after the carried values.
void check_halting_attributes(const Graph& g, const Node& loop) {
  attr_string(loop, "recipe");
  try {
    loop_selection(loop);
  } catch (const InputError& e) {
    fail(loop, e.what());
  }
  const int64_t index = attr_int(loop, "halting_index");
  if (!loop.region || loop.region->nodes.empty()) return;  // the verifier reports the missing body
  const Node& yield = g.node(loop.region->nodes.back());
  if (yield.kind != OpKind::kYield) return;
  if (index < static_cast<int64_t>(loop.operands.size()) || index >= static_cast<int64_t>(yield.operands.size())) {
    fail(loop, "halting_index must name a per-iteration yield operand");
  }
  if (g.node(yield.operands[static_cast<size_t>(index)]).type != Type{DType::kF32, {}}) fail(loop, "the halting score must be f32[]");
}

Type infer_loop_result(const Graph& g, const Node& node) {
  const Node& loop = g.node(node.operands[0]);
  if (loop.kind != OpKind::kLoop || !loop.region) fail(node, "operand is not a loop");
  const int64_t index = attr_int(node, "index");
  const auto carried = loop_carried_types(g, loop);
  if (index >= 0 && index < static_cast<int64_t>(carried.size())) return carried[static_cast<size_t>(index)];
  // Per-iteration outputs: yield operands after the carried ones, stacked over iterations.
  const ValueId yield = loop.region->nodes.empty() ? kNoValue : loop.region->nodes.back();
  if (yield == kNoValue || g.node(yield).kind != OpKind::kYield) fail(node, "loop body has no yield");
  const auto& yielded = g.node(yield).operands;
  if (index < 0 || index >= static_cast<int64_t>(yielded.size())) fail(node, "index " + std::to_string(index) + " out of range");
  Type t = g.node(yielded[static_cast<size_t>(index)]).type;
  t.dims.insert(t.dims.begin(), attr_int(loop, "bound"));
  return t;
}

// Weight-only quantized tensors: int8 payload i8[N,K] with scale f32[N] (per output channel), or
// int4 payload u8[N,K/2] (two signed nibbles a byte, low first) with scale f32[N,K/group].
Type infer_dequantize(const Graph& g, const Node& node) {
  const Type& payload = operand_type(g, node, 0);
  const Type& scale = operand_type(g, node, 1);
  const std::string& format = attr_string(node, "format");
  if (payload.rank() != 2 || scale.dtype != DType::kF32) fail(node, "payload must be 2-D and scales f32");
  const int64_t rows = payload.dims[0];
  if (format == "int8") {
    if (payload.dtype != DType::kI8 || scale.dims != std::vector<int64_t>{rows}) fail(node, "int8 needs i8[N,K] and f32[N]");
    return {DType::kF32, payload.dims};
  }
  if (format == "int4") {
    const int64_t group = attr_int(node, "group"), cols = payload.dims[1] * 2;
    if (payload.dtype != DType::kU8 || group < 2 || cols % group != 0 || scale.dims != std::vector<int64_t>{rows, cols / group}) {
      fail(node, "int4 needs u8[N,K/2] and f32[N,K/group]");
    }
    return {DType::kF32, {rows, cols}};
  }
  fail(node, "format '" + format + "' is not int8 or int4");
}

Type infer_loop_halting(const Graph& g, const Node& node) {
  const Node& loop = g.node(node.operands[0]);
  if (loop.kind != OpKind::kLoop || !loop.attrs.count("recipe")) fail(node, "operand is not a loop with a halting recipe");
  const int64_t bound = attr_int(loop, "bound");
  const std::string& field = attr_string(node, "field");
  if (field == "p") return {DType::kF32, {bound}};
  if (field == "remaining") return {DType::kF32, {bound + 1}};
  if (field == "selected_iteration" || field == "iterations_run") return {DType::kI64, {}};
  fail(node, "field '" + field + "' is not p, remaining, selected_iteration or iterations_run");
}

}  // namespace

// The patches the `grids` attribute describes: (t, h, w) triples, positive, h and w multiples of
// `merge`; the row count of every vision-tower value.
int64_t grid_patches(const Node& node) {
  const auto& grids = attr_ints(node, "grids");
  const int64_t merge = attr_int(node, "merge");
  if (merge < 1) fail(node, "merge must be positive");
  if (grids.empty() || grids.size() % 3 != 0) fail(node, "grids must hold (t, h, w) triples");
  int64_t patches = 0;
  for (size_t i = 0; i < grids.size(); i += 3) {
    const int64_t t = grids[i], h = grids[i + 1], w = grids[i + 2];
    if (t < 1 || h < 1 || w < 1 || h % merge != 0 || w % merge != 0 || h > (1 << 16) || w > (1 << 16) || t > (1 << 16)) {
      fail(node, "grid " + std::to_string(i / 3) + " must be positive with h and w multiples of " + std::to_string(merge));
    }
    patches += t * h * w;
  }
  return patches;
}

Type infer_vision_op(const Graph& g, const Node& node) {
  const Type& x = operand_type(g, node, 0);
  const int64_t patches = grid_patches(node);
  if (node.kind == OpKind::kVisionPosEmbed) {
    expect_float(node, x, "table");
    const auto side = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(x.rank() == 2 ? x.dims[0] : 0))));
    if (x.rank() != 2 || side * side != x.dims[0]) fail(node, "table " + type_to_string(x) + " must be [N, D] with N a square");
    return {DType::kF32, {patches, x.dims[1]}};
  }
  expect_f32(node, x, "input");
  if (x.rank() != 3 || x.dims[0] != patches || x.dims[2] % 4 != 0) {
    fail(node, "input " + type_to_string(x) + " must be [" + std::to_string(patches) + ", heads, head_dim] with head_dim a multiple of 4");
  }
  attr_float(node, "theta");
  if (node.operands.size() == 2) fail(node, "takes x alone or x, cos and sin");
  for (size_t i = 1; i < node.operands.size(); ++i) {
    const Type& table = operand_type(g, node, i);
    if (table != Type{DType::kF32, {patches, x.dims[2] / 2}}) {
      fail(node, "cos and sin must be f32 [" + std::to_string(patches) + ", " + std::to_string(x.dims[2] / 2) + "], not " + type_to_string(table));
    }
  }
  return x;
}

Type infer_segment_attention(const Graph& g, const Node& node) {
  const Type& q = operand_type(g, node, 0);
  for (size_t i = 0; i < 3; ++i) {
    const Type& t = operand_type(g, node, i);
    expect_f32(node, t, "q, k and v");
    if (t.rank() != 3 || t.dims != q.dims || t.dims[0] == kSeqDim) fail(node, "q, k, v must be one fixed [R, heads, head_dim]");
  }
  int64_t rows = 0;
  for (int64_t len : attr_ints(node, "segments")) {
    if (len < 1) fail(node, "segments must be positive");
    rows += len;
  }
  if (rows != q.dims[0]) fail(node, "segments cover " + std::to_string(rows) + " rows, q has " + std::to_string(q.dims[0]));
  attr_float(node, "scale");
  return q;
}

Type infer_stack(const Graph& g, const Node& node) {
  Type t = operand_type(g, node, 0);
  expect_f32(node, t, "input");
  for (size_t i = 1; i < node.operands.size(); ++i) {
    if (operand_type(g, node, i) != t) fail(node, "operand " + std::to_string(i) + " differs from operand 0 " + type_to_string(t));
  }
  t.dims.insert(t.dims.begin(), static_cast<int64_t>(node.operands.size()));
  return t;
}

std::vector<Type> loop_carried_types(const Graph& g, const Node& loop) {
  std::vector<Type> types;
  for (ValueId id : loop.operands) types.push_back(g.node(id).type);
  return types;
}

Type infer_type(const Graph& g, const Node& node) {
  expect_operands(node);
  switch (node.kind) {
    case OpKind::kInput:
      attr_string(node, "name");
      if (node.type.dtype != DType::kI64 && node.type.dtype != DType::kF32) fail(node, "inputs are i64 or f32");
      return node.type;
    case OpKind::kWeight:
    case OpKind::kBlockArg:
      return node.type;
    case OpKind::kEmbed: {
      const Type& table = operand_type(g, node, 0);
      const Type& ids = operand_type(g, node, 1);
      expect_float(node, table, "table");
      if (table.rank() != 2) fail(node, "table must be [vocab, hidden]");
      if (ids.dtype != DType::kI64 || ids.rank() != 1) fail(node, "ids must be i64[S]");
      return {DType::kF32, {ids.dims[0], table.dims[1]}};
    }
    case OpKind::kRmsNorm: {
      const Type& x = operand_type(g, node, 0);
      const Type& gamma = operand_type(g, node, 1);
      expect_f32(node, x, "input");
      expect_float(node, gamma, "gamma");
      if (x.rank() < 1 || gamma.dims != std::vector<int64_t>{x.dims.back()}) fail(node, "gamma " + type_to_string(gamma) + " does not match input " + type_to_string(x));
      if (!(attr_float(node, "eps") > 0)) fail(node, "eps must be positive");
      return x;
    }
    case OpKind::kLinear: return infer_linear(g, node);
    case OpKind::kAddRmsNorm: {
      const Type& a = operand_type(g, node, 0);
      const Type& gamma = operand_type(g, node, 2);
      expect_f32(node, a, "first operand");
      if (operand_type(g, node, 1) != a) fail(node, "operand types differ: " + type_to_string(a) + " vs " + type_to_string(operand_type(g, node, 1)));
      expect_float(node, gamma, "gamma");
      if (a.rank() < 1 || gamma.dims != std::vector<int64_t>{a.dims.back()}) fail(node, "gamma " + type_to_string(gamma) + " does not match " + type_to_string(a));
      if (!(attr_float(node, "eps") > 0)) fail(node, "eps must be positive");
      return a;
    }
    case OpKind::kFusedNorm: {
      if (g.node(node.operands[0]).kind != OpKind::kAddRmsNorm) fail(node, "operand must be an add_rms_norm");
      return operand_type(g, node, 0);
    }
    case OpKind::kAdd:
    case OpKind::kMul: {
      const Type& a = operand_type(g, node, 0);
      const Type& b = operand_type(g, node, 1);
      expect_f32(node, a, "first operand");
      if (node.kind == OpKind::kAdd && is_float_dtype(b.dtype) && b.rank() < a.rank() &&
          std::equal(b.dims.begin(), b.dims.end(), a.dims.end() - b.rank())) {
        return a;  // broadcast of a trailing-dims tensor (a bias, a positional encoding)
      }
      expect_f32(node, b, "second operand");
      if (a != b) fail(node, "operand types differ: " + type_to_string(a) + " vs " + type_to_string(b));
      return a;
    }
    case OpKind::kLayerNorm: {
      const Type& x = operand_type(g, node, 0);
      expect_f32(node, x, "input");
      for (size_t i = 1; i < 3; ++i) {
        const Type& p = operand_type(g, node, i);
        expect_float(node, p, "gamma and beta");
        if (x.rank() < 1 || p.dims != std::vector<int64_t>{x.dims.back()}) fail(node, "gamma/beta " + type_to_string(p) + " do not match input " + type_to_string(x));
      }
      if (!(attr_float(node, "eps") > 0)) fail(node, "eps must be positive");
      return x;
    }
    case OpKind::kRelu:
    case OpKind::kSigmoid:
    case OpKind::kSilu:
    case OpKind::kGelu:
    case OpKind::kGeluTanh: {
      expect_f32(node, operand_type(g, node, 0), "input");
      return operand_type(g, node, 0);
    }
    case OpKind::kReshape: return infer_reshape(g, node);
    case OpKind::kRope: return infer_rope(g, node);
    case OpKind::kAttention: return infer_attention(g, node);
    case OpKind::kTokenPositions: takes_last_occurrences(node); return infer_token_op(g, node);
    case OpKind::kTokenTypes: return infer_token_op(g, node);
    case OpKind::kGatherRows:
    case OpKind::kScatterRows: return infer_rows_op(g, node);
    case OpKind::kMeanRows: {
      const Type& x = operand_type(g, node, 0);
      expect_f32(node, x, "input");
      if (x.rank() != 2) fail(node, "input must be [K, H]");
      return {DType::kF32, {x.dims[1]}};
    }
    case OpKind::kSliceRows: {
      const Type& x = operand_type(g, node, 0);
      expect_f32(node, x, "input");
      const int64_t start = attr_int(node, "start"), count = attr_int(node, "count");
      if (x.rank() != 2 || x.dims[0] == kSeqDim) fail(node, "input must be [K, H] with K fixed");
      if (start < 0 || count < 1 || start > x.dims[0] - count) fail(node, "rows from " + std::to_string(start) + " (" + std::to_string(count) + " of them) are outside " + type_to_string(x));
      return {DType::kF32, {count, x.dims[1]}};
    }
    case OpKind::kSliceCols: {
      Type x = operand_type(g, node, 0);
      expect_f32(node, x, "input");
      const int64_t start = attr_int(node, "start"), count = attr_int(node, "count");
      if (x.rank() < 1 || start < 0 || count < 1 || start > x.dims.back() - count) fail(node, "columns outside " + type_to_string(x));
      x.dims.back() = count;
      return x;
    }
    case OpKind::kGateUpSwiglu: {
      const Type fused = infer_linear(g, node);
      if (fused.dims.back() % 2 != 0) fail(node, "the fused weight must stack gate and up rows");
      return with_last_dim(fused, fused.dims.back() / 2);
    }
    case OpKind::kDequantize: return infer_dequantize(g, node);
    case OpKind::kVisionPosEmbed:
    case OpKind::kVisionRope: return infer_vision_op(g, node);
    case OpKind::kSegmentAttention: return infer_segment_attention(g, node);
    case OpKind::kStack: return infer_stack(g, node);
    case OpKind::kLoopIndexEncoding: {
      if (operand_type(g, node, 0) != Type{DType::kI64, {}}) fail(node, "operand must be the loop index i64[]");
      const int64_t dim = attr_int(node, "dim");
      if (dim < 2 || dim % 2 != 0) fail(node, "dim must be even and positive");
      if (!(attr_float(node, "base") > 1)) fail(node, "base must exceed 1");
      return {DType::kF32, {dim}};
    }
    case OpKind::kSelectRow: {
      Type stack = operand_type(g, node, 0);
      if (stack.rank() < 1 || stack.dims[0] == kSeqDim) fail(node, "first operand must be a stack [N, ...]");
      if (operand_type(g, node, 1) != Type{DType::kI64, {}}) fail(node, "iteration must be i64[]");
      stack.dims.erase(stack.dims.begin());
      return stack;
    }
    case OpKind::kLoopHalting: return infer_loop_halting(g, node);
    case OpKind::kLoop: {
      if (attr_int(node, "bound") < 1 || attr_int(node, "bound") > (int64_t{1} << 20)) fail(node, "bound must be within 1..2^20");
      if (node.attrs.count("recipe")) check_halting_attributes(g, node);
      return operand_type(g, node, 0);
    }
    case OpKind::kLoopResult: return infer_loop_result(g, node);
    case OpKind::kYield: return {DType::kBool, {}};
    case OpKind::kCount: break;
  }
  fail(node, "unknown op");
}

bool takes_last_occurrences(const Node& n) {
  if (!n.attrs.count("occurrences")) return false;
  const std::string& mode = attr_string(n, "occurrences");
  if (mode != "exactly" && mode != "last") fail(n, "occurrences must be exactly or last, not '" + mode + "'");
  return mode == "last";
}

HaltingSelection loop_selection(const Node& loop) {
  HaltingSelection selection;
  if (loop.attrs.count("selection")) selection.rule = HaltingSelection::parse_rule(attr_string(loop, "selection"));
  if (loop.attrs.count("absorb_remaining")) selection.absorb_remaining = attr_int(loop, "absorb_remaining") != 0;
  return selection;
}

}  // namespace loopvla
