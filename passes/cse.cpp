// cse: nodes of one block with the same kind, operands, attributes and type compute the same
// value; later copies are replaced by the first. Leaves, loop structure and marked values (each a
// named observation point) are left alone.
#include <map>

#include "graph/ops.h"
#include "passes/passes.h"

namespace loopvla {
namespace {

bool mergeable(const Node& n) {
  const OpInfo& info = op_info(n.kind);
  return !info.leaf && !info.structure && !n.region && !n.attrs.count("mark");
}

bool same_value(const Node& a, const Node& b) {
  return a.kind == b.kind && a.operands == b.operands && a.attrs == b.attrs && a.type == b.type;
}

// Rewrites `block` without its duplicates; returns duplicate -> the node kept in its place.
std::map<ValueId, ValueId> merge_duplicates(Graph& g, std::vector<ValueId>& block) {
  std::vector<ValueId> kept;
  std::map<ValueId, ValueId> replaced;
  for (ValueId id : block) {
    Node& n = g.node(id);
    for (ValueId& op : n.operands) {
      if (const auto it = replaced.find(op); it != replaced.end()) op = it->second;
    }
    ValueId same = kNoValue;
    if (mergeable(n)) {
      for (ValueId k : kept) {
        if (mergeable(g.node(k)) && same_value(g.node(k), n)) {
          same = k;
          break;
        }
      }
    }
    if (same != kNoValue) {
      replaced[id] = same;
      continue;
    }
    kept.push_back(id);
  }
  if (!replaced.empty()) block = kept;
  return replaced;
}

}  // namespace

void eliminate_common_subexpressions(Graph& g) {
  for_each_block(g, [&](std::vector<ValueId>& block) {
    // Uses in nested bodies and outputs follow the block's merges.
    for (const auto& [duplicate, kept] : merge_duplicates(g, block)) replace_all_uses(g, duplicate, kept);
  });
}

}  // namespace loopvla
