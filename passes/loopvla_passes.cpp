#include "passes/loopvla_passes.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <set>

#include "graph/builder.h"
#include "graph/rewrite.h"
#include "passes/passes.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

ValueId find_top(const Graph& g, const std::function<bool(const Node&)>& match, const std::string& what) {
  for (ValueId id : g.top()) {
    if (match(g.node(id))) return id;
  }
  throw InputError("graph has no " + what + " (is it a decoder graph?)");
}

ValueId marked(const Graph& g, const std::string& label) {
  return find_top(g, [&](const Node& n) { auto it = n.attrs.find("mark"); return it != n.attrs.end() && std::get_if<std::string>(&it->second) && std::get<std::string>(it->second) == label; },
                  "value marked '" + label + "'");
}

ValueId named(const Graph& g, const std::string& name) {
  return find_top(g, [&](const Node& n) { return n.name == name; }, "node named '" + name + "'");
}

ValueId embed_node(const Graph& g) { return find_top(g, [](const Node& n) { return n.kind == OpKind::kEmbed; }, "embed op"); }

// The residual stream entering layer `layer`: the previous layer's output, or the embedding.
ValueId layer_input(const Graph& g, int64_t layer) { return layer == 0 ? embed_node(g) : marked(g, "layers." + std::to_string(layer - 1)); }

bool in_layer_range(const std::string& name, int64_t first, int64_t count) {
  if (name.rfind("layers.", 0) != 0) return false;
  const size_t dot = name.find('.', 7);
  try {
    const int64_t layer = std::stoll(name.substr(7, dot == std::string::npos ? std::string::npos : dot - 7));
    return layer >= first && layer < first + count;
  } catch (const std::exception&) {
    return false;
  }
}

}  // namespace

void truncate_layers(Graph& g, int64_t keep) {
  const ValueId last = layer_input(g, keep);
  g.node(named(g, "final_norm")).operands[0] = last;
  std::erase_if(g.outputs(), [](const auto& o) { return o.first == "logits"; });
  eliminate_dead_code(g);
}

void loopify(Graph& g, int64_t first, int64_t count, int64_t iterations) {
  const ValueId h_in = layer_input(g, first);
  const ValueId h_out = marked(g, "layers." + std::to_string(first + count - 1));
  std::vector<ValueId> body;
  for (ValueId id : g.top()) {
    if (in_layer_range(g.node(id).name, first, count)) body.push_back(id);
  }
  auto& top = g.top();
  const auto first_at = std::find(top.begin(), top.end(), body.front()) - top.begin();
  const std::set<ValueId> moved(body.begin(), body.end());
  std::erase_if(top, [&](ValueId id) { return moved.count(id) != 0; });

  const ValueId loop_id = make_loop(g, {h_in}, iterations, {}, "loop");
  Region* region = g.node(loop_id).region.get();
  const ValueId h_arg = region->args[0];
  for (ValueId id : body) {
    for (ValueId& op : g.node(id).operands) {
      if (op == h_in) op = h_arg;
    }
  }
  region->nodes = body;
  const ValueId yield_id = make_node(g, OpKind::kYield, {h_out});
  region->nodes.push_back(yield_id);

  const ValueId result_id = make_node(g, OpKind::kLoopResult, {loop_id}, {{"index", int64_t{0}}}, "loop.out");
  top.insert(top.begin() + first_at, {loop_id, result_id});
  std::set<ValueId> keep = moved;
  keep.insert(yield_id);
  replace_all_uses(g, h_out, result_id, keep);

  // Weights the body reads must be defined before the loop: hoist any that came after it.
  std::set<ValueId> body_weights;
  for (ValueId id : body) {
    for (ValueId op : g.node(id).operands) {
      if (g.node(op).kind == OpKind::kWeight) body_weights.insert(op);
    }
  }
  const size_t loop_at = static_cast<size_t>(std::find(top.begin(), top.end(), loop_id) - top.begin());
  std::set<ValueId> late;
  for (size_t i = loop_at + 1; i < top.size(); ++i) {
    if (body_weights.count(top[i])) late.insert(top[i]);
  }
  std::erase_if(top, [&](ValueId id) { return late.count(id) != 0; });
  top.insert(std::find(top.begin(), top.end(), loop_id), late.begin(), late.end());
}

}  // namespace loopvla
