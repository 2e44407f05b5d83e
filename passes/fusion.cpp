// Fusions: q/k/v projections into one linear (+ column slices), gate and up projections into one
// gate_up_swiglu. Both match on structure (the op sequence around an attention or a SwiGLU, single
// use, shapes and dtypes), as ggml_can_fuse does, never on node names; names only label the
// result. Each has a legality check separate from its rewrite. Fused weights stack the original
// rows (same dtype, bytes concatenated), so the arithmetic per output is unchanged.
#include <algorithm>
#include <memory>
#include <set>

#include "graph/constants.h"
#include "passes/passes.h"

namespace loopvla {
namespace {

const WeightRef& weight_of(const Graph& g, ValueId w) { return *g.find_weight(attr_string(g.node(w), "name")); }

// A name for a stacked weight that no other weight has (add_constant would reuse that one).
std::string unused_weight_name(const Graph& g, const std::string& wanted) {
  std::string name = wanted;
  for (int i = 1; g.find_weight(name) != nullptr; ++i) name = wanted + "." + std::to_string(i);
  return name;
}

// Stacks the rows of same-dtype 2-D (or 1-D bias) weights into a new weight the graph owns.
ValueId stack_weights(Graph& g, const std::vector<ValueId>& parts, const std::string& name) {
  const WeightRef& first = weight_of(g, parts[0]);
  auto bytes = std::make_shared<std::vector<std::byte>>();
  std::vector<int64_t> shape = first.shape;
  shape[0] = 0;
  for (ValueId p : parts) {
    const WeightRef& w = weight_of(g, p);
    const std::span<const std::byte> part = resident_bytes(w);
    bytes->insert(bytes->end(), part.begin(), part.end());
    shape[0] += w.shape[0];
  }
  return add_constant(g, unused_weight_name(g, name), first.dtype, shape, bytes);
}

// The label the fused node and weights get: the projections' common dotted prefix
// ("layers.3.attn." for layers.3.attn.q/k/v).
std::string common_label(const Graph& g, const std::vector<ValueId>& nodes) {
  std::string prefix = g.node(nodes[0]).name;
  for (ValueId id : nodes) {
    const std::string& name = g.node(id).name;
    size_t n = 0;
    while (n < prefix.size() && n < name.size() && prefix[n] == name[n]) ++n;
    prefix.resize(n);
  }
  return prefix.substr(0, prefix.rfind('.') == std::string::npos ? 0 : prefix.rfind('.') + 1);
}

// Same input, weights (and biases, all or none) constant and of one dtype: the projections are then
// independent row blocks of one product with their stacked weights.
bool projections_stack(const Graph& g, const std::vector<ValueId>& projections) {
  const Node& first = g.node(projections[0]);
  for (ValueId id : projections) {
    const Node& n = g.node(id);
    if (n.kind != OpKind::kLinear || n.operands[0] != first.operands[0] || n.operands.size() != first.operands.size()) return false;
    for (size_t i = 1; i < n.operands.size(); ++i) {
      const Node& w = g.node(n.operands[i]);
      if (w.kind != OpKind::kWeight || w.type.dtype != g.node(first.operands[i]).type.dtype) return false;
    }
  }
  return std::set<ValueId>(projections.begin(), projections.end()).size() == projections.size();
}

bool all_in_block(const std::vector<ValueId>& block, const std::vector<ValueId>& ids) {
  return std::all_of(ids.begin(), ids.end(), [&](ValueId id) { return std::find(block.begin(), block.end(), id) != block.end(); });
}

// Follows an attention operand back through the per-head ops between a projection and attention
// (head reshape, q/k norm, rotary embedding) to the projection: the path, projection last (empty
// when there is no linear at its end).
std::vector<ValueId> path_to_projection(const Graph& g, ValueId value) {
  std::vector<ValueId> path = {value};
  while (g.node(path.back()).kind != OpKind::kLinear) {
    const Node& n = g.node(path.back());
    if (n.kind != OpKind::kReshape && n.kind != OpKind::kRmsNorm && n.kind != OpKind::kRope) return {};
    path.push_back(n.operands[0]);
  }
  return path;
}

struct QkvMatch {
  std::vector<ValueId>* block;
  QkvProjections p;
};

}  // namespace

std::optional<QkvProjections> qkv_projections_of(const Graph& g, ValueId attention) {
  const Node& a = g.node(attention);
  if (a.kind != OpKind::kAttention) return std::nullopt;
  std::vector<ValueId> ends;
  for (size_t i = 0; i < 3; ++i) {
    const std::vector<ValueId> path = path_to_projection(g, a.operands[i]);
    if (path.empty()) return std::nullopt;
    ends.push_back(path.back());
  }
  return QkvProjections{attention, ends[0], ends[1], ends[2]};
}

bool qkv_fusion_legal(const Graph& g, const Users& users, const QkvProjections& p) {
  if (!projections_stack(g, {p.q, p.k, p.v})) return false;
  // Each projection and per-head node on the way is read only by the next one on the path.
  for (size_t i = 0; i < 3; ++i) {
    for (ValueId id : path_to_projection(g, g.node(p.attention).operands[i])) {
      if (users.of(id).size() != 1) return false;
    }
  }
  return true;
}

void fuse_qkv(Graph& g) {
  const Users users(g);
  std::vector<QkvMatch> matches;
  for_each_site(g, [&](const NodeSite& site) {
    const auto p = qkv_projections_of(g, site.id());
    if (p && all_in_block(site.block, {p->q, p->k, p->v}) && qkv_fusion_legal(g, users, *p)) matches.push_back({&site.block, *p});
  });
  for (const auto& [block, m] : matches) {
    // Copies: adding nodes may move the arena.
    const std::vector<ValueId> qo = g.node(m.q).operands, ko = g.node(m.k).operands, vo = g.node(m.v).operands;
    const std::string label = common_label(g, {m.q, m.k, m.v});
    std::vector<ValueId> operands = {qo[0], stack_weights(g, {qo[1], ko[1], vo[1]}, label + "qkv.fused_weight")};
    if (qo.size() == 3) operands.push_back(stack_weights(g, {qo[2], ko[2], vo[2]}, label + "qkv.fused_bias"));
    const ValueId fused = make_node(g, OpKind::kLinear, operands, {}, label + "qkv");
    int64_t start = 0;
    std::vector<ValueId> inserted = {fused};
    for (ValueId old : {m.q, m.k, m.v}) {
      const int64_t count = g.node(old).type.dims.back();
      const ValueId slice = make_node(g, OpKind::kSliceCols, {fused}, {{"start", start}, {"count", count}}, g.node(old).name);
      start += count;
      replace_all_uses(g, old, slice);
      inserted.push_back(slice);
    }
    // Before the first of the three in block order (any of their users may sit between them); their
    // shared input is defined before all of them.
    const ValueId first = *std::find_if(block->begin(), block->end(), [&](ValueId id) { return id == m.q || id == m.k || id == m.v; });
    insert_before(*block, first, inserted);
    const QkvProjections fused_away = m;  // clang 14 cannot capture structured bindings
    std::erase_if(*block, [&](ValueId id) { return id == fused_away.q || id == fused_away.k || id == fused_away.v; });
  }
}

std::optional<GateUpProjections> gate_up_projections_of(const Graph& g, ValueId mul) {
  const Node& m = g.node(mul);
  if (m.kind != OpKind::kMul) return std::nullopt;
  const ValueId act = m.operands[0], up = m.operands[1];
  if (g.node(act).kind != OpKind::kSilu || g.node(up).kind != OpKind::kLinear) return std::nullopt;
  const ValueId gate = g.node(act).operands[0];
  if (g.node(gate).kind != OpKind::kLinear) return std::nullopt;
  return GateUpProjections{mul, act, gate, up};
}

bool gate_up_fusion_legal(const Graph& g, const Users& users, const GateUpProjections& p) {
  if (!projections_stack(g, {p.gate, p.up})) return false;
  // The gate's activation and both projections are intermediate: nothing else may read them.
  return users.only_user_is(p.gate, p.act) && users.only_user_is(p.act, p.mul) && users.only_user_is(p.up, p.mul);
}

void fuse_gate_up(Graph& g) {
  const Users users(g);
  struct Match {
    std::vector<ValueId>* block;
    GateUpProjections p;
  };
  std::vector<Match> matches;
  for_each_site(g, [&](const NodeSite& site) {
    const auto p = gate_up_projections_of(g, site.id());
    if (p && all_in_block(site.block, {p->act, p->gate, p->up}) && gate_up_fusion_legal(g, users, *p)) matches.push_back({&site.block, *p});
  });
  for (const auto& [block, m] : matches) {
    const std::vector<ValueId> go = g.node(m.gate).operands, uo = g.node(m.up).operands;
    const std::string label = common_label(g, {m.gate, m.up});
    std::vector<ValueId> operands = {go[0], stack_weights(g, {go[1], uo[1]}, label + "gate_up.fused_weight")};
    if (go.size() == 3) operands.push_back(stack_weights(g, {go[2], uo[2]}, label + "gate_up.fused_bias"));
    const ValueId fused = make_node(g, OpKind::kGateUpSwiglu, operands, {}, label + "gate_up_swiglu");
    if (g.node(m.mul).attrs.count("mark")) {
      const AttrValue mark = g.node(m.mul).attrs.at("mark");
      g.node(fused).attrs["mark"] = mark;
    }
    replace_all_uses(g, m.mul, fused);
    *std::find(block->begin(), block->end(), m.mul) = fused;
    const std::set<ValueId> old = {m.gate, m.up, m.act};
    std::erase_if(*block, [&](ValueId id) { return old.count(id) != 0; });
  }
}

}  // namespace loopvla
