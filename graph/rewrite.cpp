#include "graph/rewrite.h"

#include <algorithm>
#include <memory>
#include <stdexcept>

#include "graph/type_rules.h"

namespace loopvla {
namespace {

void walk_sites(Graph& g, std::vector<ValueId>& block, ValueId loop, const std::function<void(const NodeSite&)>& fn) {
  for (size_t i = 0; i < block.size(); ++i) {
    fn(NodeSite{block, i, loop});
    if (Region* body = g.node(block[i]).region.get()) walk_sites(g, body->nodes, block[i], fn);
  }
}

void walk_nodes(const Graph& g, const std::vector<ValueId>& block, ValueId loop, const std::function<void(ValueId, ValueId)>& fn) {
  for (ValueId id : block) {
    fn(id, loop);
    if (const Region* body = g.node(id).region.get()) walk_nodes(g, body->nodes, id, fn);
  }
}

void walk_blocks(Graph& g, std::vector<ValueId>& block, const std::function<void(std::vector<ValueId>&)>& fn) {
  fn(block);
  for (ValueId id : block) {
    if (Region* body = g.node(id).region.get()) walk_blocks(g, body->nodes, fn);
  }
}

std::vector<ValueId>::iterator position_of(std::vector<ValueId>& block, ValueId anchor) {
  const auto it = std::find(block.begin(), block.end(), anchor);
  if (it == block.end()) throw std::logic_error("rewrite: %" + std::to_string(anchor) + " is not in the block");
  return it;
}

}  // namespace

void for_each_site(Graph& graph, const std::function<void(const NodeSite&)>& fn) { walk_sites(graph, graph.top(), kNoValue, fn); }

void for_each_node(const Graph& graph, const std::function<void(ValueId)>& fn) {
  walk_nodes(graph, graph.top(), kNoValue, [&](ValueId id, ValueId) { fn(id); });
}

TokenPlaceholders token_placeholders(const Graph& graph, const std::string& name) {
  TokenPlaceholders found;
  for_each_node(graph, [&](ValueId id) {
    const Node& node = graph.node(id);
    if (node.kind != OpKind::kTokenPositions || node.name != name) return;
    found.ids = attr_ints(node, "token_ids");
    found.count = attr_int(node, "count");
  });
  return found;
}

void for_each_node_with_loop(const Graph& graph, const std::function<void(ValueId, ValueId)>& fn) {
  walk_nodes(graph, graph.top(), kNoValue, fn);
}

void for_each_block(Graph& graph, const std::function<void(std::vector<ValueId>&)>& fn) { walk_blocks(graph, graph.top(), fn); }

Users::Users(const Graph& graph) {
  for_each_node(graph, [&](ValueId id) {
    for (ValueId op : graph.node(id).operands) users_[op].push_back(id);
  });
  for (const auto& [name, id] : graph.outputs()) users_[id].push_back(kNoValue);
}

const std::vector<ValueId>& Users::of(ValueId value) const {
  static const std::vector<ValueId> kNone;
  const auto it = users_.find(value);
  return it == users_.end() ? kNone : it->second;
}

void replace_all_uses(Graph& graph, ValueId from, ValueId to, const std::set<ValueId>& keep) {
  for_each_node(graph, [&](ValueId id) {
    if (keep.count(id)) return;
    for (ValueId& op : graph.node(id).operands) {
      if (op == from) op = to;
    }
  });
  for (auto& [name, id] : graph.outputs()) {
    if (id == from) id = to;
  }
}

void insert_before(std::vector<ValueId>& block, ValueId anchor, std::span<const ValueId> ids) {
  block.insert(position_of(block, anchor), ids.begin(), ids.end());
}

void insert_after(std::vector<ValueId>& block, ValueId anchor, std::span<const ValueId> ids) {
  block.insert(position_of(block, anchor) + 1, ids.begin(), ids.end());
}

ValueId add_typed_node(Graph& graph, Node node) {
  node.type = infer_type(graph, node);
  return graph.add_node(std::move(node));
}

ValueId make_node(Graph& graph, OpKind kind, std::vector<ValueId> operands, Attributes attrs, std::string name) {
  Node n;
  n.kind = kind;
  n.operands = std::move(operands);
  n.attrs = std::move(attrs);
  n.name = std::move(name);
  return add_typed_node(graph, std::move(n));
}

ValueId make_loop(Graph& graph, const std::vector<ValueId>& carried, int64_t bound, Attributes attrs, std::string name) {
  Node loop;
  loop.kind = OpKind::kLoop;
  loop.operands = carried;
  loop.attrs = std::move(attrs);
  loop.attrs["bound"] = bound;
  loop.attrs["carried"] = static_cast<int64_t>(carried.size());
  loop.name = std::move(name);
  loop.region = std::make_unique<Region>();
  Region* body = loop.region.get();  // heap-allocated: stays put while the arena grows
  const ValueId id = add_typed_node(graph, std::move(loop));
  for (ValueId c : carried) {
    Node arg;
    arg.kind = OpKind::kBlockArg;
    arg.type = graph.node(c).type;
    body->args.push_back(add_typed_node(graph, std::move(arg)));
  }
  Node index;
  index.kind = OpKind::kBlockArg;
  index.type = {DType::kI64, {}};
  body->args.push_back(add_typed_node(graph, std::move(index)));
  return id;
}

}  // namespace loopvla
