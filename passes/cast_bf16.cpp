// cast_bf16: the graph computes its decoder-layer linears in bf16 (weights bf16, activations rounded
// to bf16 at the GEMM input, f32 accumulation: runtime/kernels.h). It records the choice as the
// graph attribute `precision = "bf16"`, which the interpreter and code generation honour, and
// makes every decoder-layer linear weight (names under model.layers., and the fused weights of
// layers.*: the quantizer's selection) BF16: an F32 weight is rounded once here (nearest-even), a
// BF16 one is left as it is, so a BF16 checkpoint is never expanded. Heads, embeddings and norms
// keep their dtype (and so stay f32 compute).
#include <memory>
#include <set>
#include <span>
#include <vector>

#include "graph/ir.h"
#include "passes/passes.h"
#include "runtime/dtype.h"

namespace loopvla {
namespace {

// Replaces F32 weight `name` by its BF16 rounding (same name, same shape) and retypes its node.
void round_to_bf16(Graph& g, ValueId weight_node) {
  const std::string name = attr_string(g.node(weight_node), "name");
  const WeightRef ref = *g.find_weight(name);
  const std::vector<float> values = weight_floats(ref);
  auto bits = std::make_shared<std::vector<uint16_t>>(values.size());
  for (size_t i = 0; i < values.size(); ++i) (*bits)[i] = f32_to_bf16(values[i]);
  g.remove_weight(name);
  g.add_weight(name, WeightRef{DType::kBF16, ref.shape, std::as_bytes(std::span<const uint16_t>(*bits)), nullptr});
  g.keep_alive(std::move(bits));
  g.node(weight_node).type.dtype = DType::kBF16;
}

}  // namespace

void cast_bf16(Graph& g) {
  g.attrs()["precision"] = std::string("bf16");
  std::set<ValueId> done;
  for (ValueId linear : quantizable_linears(g, QuantizeOptions{})) {
    const ValueId w = g.node(linear).operands[1];
    if (g.node(w).kind != OpKind::kWeight || !done.insert(w).second) continue;  // already quantized, or shared
    const WeightRef* ref = g.find_weight(attr_string(g.node(w), "name"));
    if (ref != nullptr && ref->dtype == DType::kF32) round_to_bf16(g, w);
  }
}

}  // namespace loopvla
