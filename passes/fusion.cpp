// Fusions: q/k/v projections into one linear (+ column slices), gate and up projections into one
// gate_up_swiglu. Each has a legality check separate from its rewrite. Fused weights stack the
// original rows (same dtype, bytes concatenated), so the arithmetic per output is unchanged.
#include <algorithm>
#include <cstring>
#include <functional>
#include <memory>
#include <set>

#include "graph/constants.h"
#include "graph/type_rules.h"
#include "passes/passes.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

using Users = std::map<ValueId, std::vector<ValueId>>;

void walk(Graph& g, std::vector<ValueId>& block, const std::function<void(std::vector<ValueId>&, size_t)>& fn) {
  for (size_t i = 0; i < block.size(); ++i) {
    fn(block, i);
    if (g.node(block[i]).region) walk(g, g.node(block[i]).region->nodes, fn);
  }
}

Users users_of(Graph& g) {
  Users users;
  walk(g, g.top(), [&](std::vector<ValueId>& block, size_t i) {
    for (ValueId op : g.node(block[i]).operands) users[op].push_back(block[i]);
  });
  for (const auto& [name, id] : g.outputs()) users[id].push_back(kNoValue);
  return users;
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

const WeightRef& weight_of(const Graph& g, ValueId w) { return *g.find_weight(attr_string(g.node(w), "name")); }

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
  return add_constant(g, name, first.dtype, shape, bytes);
}

ValueId new_node(Graph& g, OpKind kind, std::vector<ValueId> operands, Attributes attrs, std::string name) {
  Node n;
  n.kind = kind;
  n.operands = std::move(operands);
  n.attrs = std::move(attrs);
  n.name = std::move(name);
  n.type = infer_type(g, n);
  return g.add_node(std::move(n));
}

void replace_everywhere(Graph& g, ValueId from, ValueId to) {
  walk(g, g.top(), [&](std::vector<ValueId>& block, size_t i) {
    for (ValueId& op : g.node(block[i]).operands) if (op == from) op = to;
  });
  for (auto& [name, id] : g.outputs()) if (id == from) id = to;
}

struct QkvMatch {
  ValueId q, k, v;
};

// Legal when q, k, v are linears of the same input whose weights (and biases, all or none) share a
// dtype; they are then independent rows of one product.
bool qkv_fusion_legal(const Graph& g, const QkvMatch& m) {
  const Node &q = g.node(m.q), &k = g.node(m.k), &v = g.node(m.v);
  for (const Node* n : {&q, &k, &v}) {
    if (n->kind != OpKind::kLinear || n->operands[0] != q.operands[0] || n->operands.size() != q.operands.size()) return false;
    if (g.node(n->operands[1]).type.dtype != g.node(q.operands[1]).type.dtype) return false;
    if (n->operands.size() == 3 && g.node(n->operands[2]).type.dtype != g.node(q.operands[2]).type.dtype) return false;
  }
  return true;
}

}  // namespace

void fuse_qkv(Graph& g) {
  std::vector<std::pair<std::vector<ValueId>*, QkvMatch>> matches;
  walk(g, g.top(), [&](std::vector<ValueId>& block, size_t i) {
    const Node& n = g.node(block[i]);
    if (n.kind != OpKind::kLinear || !ends_with(n.name, ".attn.q")) return;
    const std::string base = n.name.substr(0, n.name.size() - 1);
    QkvMatch m{block[i], kNoValue, kNoValue};
    for (ValueId other : block) {
      if (g.node(other).name == base + "k") m.k = other;
      if (g.node(other).name == base + "v") m.v = other;
    }
    if (m.k != kNoValue && m.v != kNoValue && qkv_fusion_legal(g, m)) matches.emplace_back(&block, m);
  });
  for (auto& [block, m] : matches) {
    // Copies: adding nodes may move the arena.
    const std::vector<ValueId> qo = g.node(m.q).operands, ko = g.node(m.k).operands, vo = g.node(m.v).operands;
    const std::string base = g.node(m.q).name.substr(0, g.node(m.q).name.size() - 1);
    std::vector<ValueId> operands = {qo[0], stack_weights(g, {qo[1], ko[1], vo[1]}, base + "qkv.fused_weight")};
    if (qo.size() == 3) operands.push_back(stack_weights(g, {qo[2], ko[2], vo[2]}, base + "qkv.fused_bias"));
    const ValueId fused = new_node(g, OpKind::kLinear, operands, {}, base + "qkv");
    int64_t start = 0;
    std::vector<ValueId> inserted = {fused};
    for (ValueId old : {m.q, m.k, m.v}) {
      const int64_t count = g.node(old).type.dims.back();
      const ValueId slice = new_node(g, OpKind::kSliceCols, {fused}, {{"start", start}, {"count", count}}, g.node(old).name);
      start += count;
      replace_everywhere(g, old, slice);
      inserted.push_back(slice);
    }
    const auto at = std::find(block->begin(), block->end(), m.q);
    block->insert(at, inserted.begin(), inserted.end());
    const QkvMatch fused_away = m;  // clang 14 cannot capture structured bindings
    std::erase_if(*block, [&](ValueId id) { return id == fused_away.q || id == fused_away.k || id == fused_away.v; });
  }
}

void fuse_gate_up(Graph& g) {
  const Users users = users_of(g);
  struct Match {
    std::vector<ValueId>* block;
    ValueId mul, act, gate, up;
  };
  std::vector<Match> matches;
  auto only_user_is = [&](ValueId v, ValueId user) { const auto it = users.find(v); return it != users.end() && it->second == std::vector<ValueId>{user}; };
  walk(g, g.top(), [&](std::vector<ValueId>& block, size_t i) {
    const Node& mul = g.node(block[i]);
    if (mul.kind != OpKind::kMul) return;
    const ValueId act = mul.operands[0], up = mul.operands[1];
    if (g.node(act).kind != OpKind::kSilu || g.node(up).kind != OpKind::kLinear) return;
    const ValueId gate = g.node(act).operands[0];
    const Node &gn = g.node(gate), &un = g.node(up);
    // Legal: gate and up read the same input with same-dtype weights, all-or-no biases, and the
    // intermediate values have no other users.
    if (gn.kind != OpKind::kLinear || gn.operands[0] != un.operands[0] || gn.operands.size() != un.operands.size()) return;
    if (g.node(gn.operands[1]).type.dtype != g.node(un.operands[1]).type.dtype) return;
    if (!only_user_is(gate, act) || !only_user_is(act, block[i]) || !only_user_is(up, block[i])) return;
    matches.push_back({&block, block[i], act, gate, up});
  });
  for (const Match& m : matches) {
    const std::vector<ValueId> go = g.node(m.gate).operands, uo = g.node(m.up).operands;
    const std::string gate_name = g.node(m.gate).name;
    const std::string base = gate_name.substr(0, gate_name.size() - 4);  // "<label>.mlp."
    std::vector<ValueId> operands = {go[0], stack_weights(g, {go[1], uo[1]}, base + "gate_up.fused_weight")};
    if (go.size() == 3) operands.push_back(stack_weights(g, {go[2], uo[2]}, base + "gate_up.fused_bias"));
    const ValueId fused = new_node(g, OpKind::kGateUpSwiglu, operands, {}, base + "gate_up_swiglu");
    const std::set<ValueId> old = {m.gate, m.up, m.act, m.mul};
    if (g.node(m.mul).attrs.count("mark")) {
      const AttrValue mark = g.node(m.mul).attrs.at("mark");
      g.node(fused).attrs["mark"] = mark;
    }
    replace_everywhere(g, m.mul, fused);
    *std::find(m.block->begin(), m.block->end(), m.mul) = fused;
    std::erase_if(*m.block, [&](ValueId id) { return id != fused && old.count(id); });
  }
}

}  // namespace loopvla
