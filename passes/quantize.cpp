// Weight-only quantization. Encoding in the file (documented in README "Quantized tensors"):
//   int8: <weight>.q8    i8[N, K]    q = round(w / s), s = max|w_row| / 127 per output row
//         <weight>.scale f32[N]
//   int4: <weight>.q4    u8[N, K/2]  two signed nibbles per byte (low nibble = even column),
//         <weight>.scale f32[N, K/g] q in [-7, 7], s = max|w_group| / 7 per group of g inputs
// A dequantize op at top level feeds each quantized linear, so weights stay constant across loop
// iterations while the file holds only the integer payload and scales.
#include <algorithm>
#include <cmath>
#include <memory>

#include "graph/constants.h"
#include "graph/ops.h"
#include "graph/rewrite.h"
#include "passes/calibrate.h"
#include "passes/passes.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

constexpr const char* kTowerWeights = "model.visual.";  // the vision tower's weights (QuantizeOptions::tower)

// Returns the dequantize node standing in for weight node `w`.
ValueId quantize_one(Graph& g, ValueId w, const QuantizeOptions& o) {
  const std::string name = attr_string(g.node(w), "name");
  const WeightRef ref = *g.find_weight(name);
  const int64_t rows = ref.shape[0], cols = ref.shape[1];
  const std::vector<float> values = weight_floats(ref);
  ValueId payload, scale;
  Attributes attrs;
  const bool int8 = o.format == "int8";
  const int64_t group = int8 ? cols : o.group;  // int8: one scale per output row
  if (!int8 && (cols % group != 0 || cols % 2 != 0)) {
    throw InputError("int4:g" + std::to_string(group) + ": weight '" + name + "' has " + std::to_string(cols) + " inputs, not a multiple of the group");
  }
  const Activations* x = nullptr;
  if (o.calibration != nullptr) {
    const auto it = o.calibration->find(name);
    if (it != o.calibration->end() && it->second.samples > 0) x = &it->second;
  }
  const int max_code = int8 ? 127 : 7;
  const QuantCodes codes = x != nullptr ? calibrate_weight(values, rows, cols, group, max_code, x->rows, x->samples) : round_weight(values, rows, cols, group, max_code);
  auto s = std::make_shared<std::vector<float>>(codes.scales);
  if (int8) {
    payload = add_constant(g, name + ".q8", DType::kI8, ref.shape, std::make_shared<std::vector<int8_t>>(codes.q));
    scale = add_constant(g, name + ".scale", DType::kF32, {rows}, s);
    attrs = {{"format", std::string("int8")}};
  } else {
    auto q = std::make_shared<std::vector<uint8_t>>(static_cast<size_t>(rows * cols / 2), 0);
    for (int64_t i = 0; i < rows * cols; ++i) {
      const uint8_t nibble = static_cast<uint8_t>(codes.q[static_cast<size_t>(i)] & 0xf);
      (*q)[static_cast<size_t>(i / 2)] |= (i % 2 == 0) ? nibble : static_cast<uint8_t>(nibble << 4);
    }
    payload = add_constant(g, name + ".q4", DType::kU8, {rows, cols / 2}, q);
    scale = add_constant(g, name + ".scale", DType::kF32, {rows, cols / group}, s);
    attrs = {{"format", std::string("int4")}, {"group", group}};
  }
  const ValueId id = make_node(g, OpKind::kDequantize, {payload, scale}, attrs, name + ".dequantized");
  // After its payload and scale (inserted at the front), before any user.
  g.top().insert(g.top().begin() + 2, id);
  return id;
}

}  // namespace

std::vector<ValueId> quantizable_linears(Graph& g, const QuantizeOptions& o) {
  std::vector<ValueId> linears;
  for_each_node(g, [&](ValueId id) {
    const Node& n = g.node(id);
    const int weight_operand = op_info(n.kind).weight_operand;
    if (weight_operand < 0) return;
    const std::string name = attr_string(g.node(n.operands[static_cast<size_t>(weight_operand)]), "name");
    const bool selected = name.find(o.include) != std::string::npos || (name.find(".fused_weight") != std::string::npos && n.name.rfind("layers.", 0) == 0) ||
                          (o.tower && name.rfind(kTowerWeights, 0) == 0);
    if (selected && (o.keep_f32.empty() || name.find(o.keep_f32) == std::string::npos)) linears.push_back(id);
  });
  return linears;
}

void quantize_weights(Graph& g, const QuantizeOptions& o) {
  if (o.format == "none") return;
  if (o.tower && std::none_of(g.weights().begin(), g.weights().end(), [](const auto& w) { return w.first.rfind(kTowerWeights, 0) == 0; })) {
    throw InputError("--quantize-tower: the model has no vision tower (no " + std::string(kTowerWeights) + "* weights; convert with --image-grid)");
  }
  if (o.format != "int8" && o.format != "int4") throw InputError("--quantize '" + o.format + "' is not none, int8 or int4:gG");
  if (o.format == "int4" && o.group != 32 && o.group != 64 && o.group != 128) throw InputError("int4 group size must be 32, 64 or 128");
  // Collect first: quantizing inserts nodes into the blocks being walked.
  const std::vector<ValueId> linears = quantizable_linears(g, o);
  std::map<ValueId, ValueId> replacement;  // weight node -> dequantize node
  for (ValueId id : linears) {
    const size_t operand = static_cast<size_t>(op_info(g.node(id).kind).weight_operand);
    const ValueId w = g.node(id).operands[operand];
    if (!replacement.count(w)) replacement[w] = quantize_one(g, w, o);
    g.node(id).operands[operand] = replacement[w];
  }
}

}  // namespace loopvla
