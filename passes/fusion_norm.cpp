// Residual add + RMSNorm: where a normalization reads an add (the residual stream), one pass over
// the rows computes both: `add_rms_norm(a, b, gamma)` is the sum (the residual, for its other
// users) and its companion `fused_norm(that)` the normalized value. The legality check is separate
// from the rewrite; the fused kernel runs the same per-row add and RMSNorm, so results are
// bit-identical.
#include <algorithm>
#include <functional>

#include "graph/type_rules.h"
#include "passes/passes.h"

namespace loopvla {
namespace {

}  // namespace

bool add_norm_fusion_legal(const Graph& g, ValueId add, ValueId norm) {
  const Node &a = g.node(add), &n = g.node(norm);
  if (a.kind != OpKind::kAdd || n.kind != OpKind::kRmsNorm || n.operands[0] != add) return false;
  if (g.node(a.operands[0]).type != g.node(a.operands[1]).type || a.type.dtype != DType::kF32) return false;
  return g.node(n.operands[1]).kind == OpKind::kWeight;
}

namespace {

struct NormMatch {
  std::vector<ValueId>* block;
  ValueId add, norm;
};

void find_matches(Graph& g, std::vector<ValueId>& block, std::vector<NormMatch>& out) {
  for (size_t i = 0; i < block.size(); ++i) {
    const Node& n = g.node(block[i]);
    if (n.region) find_matches(g, n.region->nodes, out);
    if (n.kind != OpKind::kRmsNorm) continue;
    const ValueId add = n.operands[0];
    const bool same_block = std::find(block.begin(), block.begin() + static_cast<long>(i), add) != block.begin() + static_cast<long>(i);
    const bool taken = std::any_of(out.begin(), out.end(), [&](const NormMatch& m) { return m.add == add; });
    if (same_block && !taken && add_norm_fusion_legal(g, add, block[i])) out.push_back({&block, add, block[i]});
  }
}

}  // namespace

void fuse_add_rms_norm(Graph& g) {
  std::vector<NormMatch> matches;
  find_matches(g, g.top(), matches);
  for (const NormMatch& m : matches) {
    const Node norm = [&] {  // copied: adding nodes may move the arena
      Node copy;
      copy.operands = g.node(m.norm).operands;
      copy.attrs = g.node(m.norm).attrs;
      copy.name = g.node(m.norm).name;
      return copy;
    }();
    // The gain is a leaf: where the builder placed it after the add, it moves up to the add.
    const auto gamma_at = std::find(m.block->begin(), m.block->end(), norm.operands[1]);
    if (gamma_at != m.block->end() && gamma_at > std::find(m.block->begin(), m.block->end(), m.add)) {
      m.block->erase(gamma_at);
      m.block->insert(std::find(m.block->begin(), m.block->end(), m.add), norm.operands[1]);
    }
    Node& add = g.node(m.add);
    add.kind = OpKind::kAddRmsNorm;
    add.operands.push_back(norm.operands[1]);
    add.attrs["eps"] = norm.attrs.at("eps");
    Node fused;
    fused.kind = OpKind::kFusedNorm;
    fused.operands = {m.add};
    fused.name = norm.name;
    if (norm.attrs.count("mark")) fused.attrs["mark"] = norm.attrs.at("mark");
    fused.type = infer_type(g, fused);
    const ValueId fused_id = g.add_node(std::move(fused));
    std::function<void(std::vector<ValueId>&)> redirect = [&](std::vector<ValueId>& block) {
      for (ValueId id : block) {
        for (ValueId& op : g.node(id).operands) if (op == m.norm) op = fused_id;
        if (g.node(id).region) redirect(g.node(id).region->nodes);
      }
    };
    redirect(g.top());
    for (auto& [name, id] : g.outputs()) if (id == m.norm) id = fused_id;
    std::erase(*m.block, m.norm);
    m.block->insert(std::find(m.block->begin(), m.block->end(), m.add) + 1, fused_id);
  }
}

}  // namespace loopvla
