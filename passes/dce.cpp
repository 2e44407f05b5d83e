#include <set>

#include "passes/passes.h"

namespace loopvla {
namespace {

// Marks `id` and everything it depends on, through loop bodies.
void mark_live(const Graph& g, ValueId id, std::set<ValueId>& live) {
  std::vector<ValueId> stack = {id};
  while (!stack.empty()) {
    const ValueId v = stack.back();
    stack.pop_back();
    if (!live.insert(v).second) continue;
    const Node& n = g.node(v);
    for (ValueId op : n.operands) stack.push_back(op);
    if (n.region) {
      for (ValueId inner : n.region->nodes) stack.push_back(inner);
      for (ValueId arg : n.region->args) live.insert(arg);
    }
  }
}

}  // namespace

void eliminate_dead_code(Graph& graph) {
  std::set<ValueId> live;
  for (const auto& [name, id] : graph.outputs()) mark_live(graph, id, live);
  std::vector<ValueId> kept;
  std::set<std::string> used_weights;
  for (ValueId id : graph.top()) {
    const Node& n = graph.node(id);
    if (!live.count(id) && n.kind != OpKind::kInput) continue;
    kept.push_back(id);
    if (n.kind == OpKind::kWeight) used_weights.insert(attr_string(n, "name"));
  }
  graph.top() = std::move(kept);
  // Loop bodies keep every node: the body is one unit, reused each iteration.
  std::vector<std::string> unused;
  for (const auto& [name, ref] : graph.weights()) {
    if (!used_weights.count(name)) unused.push_back(name);
  }
  for (const auto& name : unused) graph.remove_weight(name);
}

}  // namespace loopvla
