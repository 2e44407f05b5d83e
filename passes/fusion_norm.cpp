// Residual add + RMSNorm: where a normalization reads an add (the residual stream), one pass over
// the rows computes both: `add_rms_norm(a, b, gamma)` is the sum (the residual, for its other
// users) and its companion `fused_norm(that)` the normalized value. The legality check is separate
// from the rewrite; the fused kernel runs the same per-row add and RMSNorm, so results are
// bit-identical.
#include <algorithm>

#include "passes/passes.h"

namespace loopvla {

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

std::vector<NormMatch> find_matches(Graph& g) {
  std::vector<NormMatch> out;
  for_each_site(g, [&](const NodeSite& site) {
    const Node& n = g.node(site.id());
    if (n.kind != OpKind::kRmsNorm) return;
    const ValueId add = n.operands[0];
    const auto before = site.block.begin() + static_cast<long>(site.index);
    const bool same_block = std::find(site.block.begin(), before, add) != before;
    const bool taken = std::any_of(out.begin(), out.end(), [&](const NormMatch& m) { return m.add == add; });
    if (same_block && !taken && add_norm_fusion_legal(g, add, site.id())) out.push_back({&site.block, add, site.id()});
  });
  return out;
}

}  // namespace

void fuse_add_rms_norm(Graph& g) {
  for (const NormMatch& m : find_matches(g)) {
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
    Attributes fused_attrs;
    if (norm.attrs.count("mark")) fused_attrs["mark"] = norm.attrs.at("mark");
    const ValueId fused_id = make_node(g, OpKind::kFusedNorm, {m.add}, std::move(fused_attrs), norm.name);
    replace_all_uses(g, m.norm, fused_id);
    std::erase(*m.block, m.norm);
    insert_after(*m.block, m.add, {&fused_id, 1});
  }
}

}  // namespace loopvla
