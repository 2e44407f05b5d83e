#include "interpreter/model_inputs.h"

#include <algorithm>

#include "runtime/error.h"
#include "runtime/positions.h"

namespace loopvla {
namespace {

const Node* find_input(const Graph& g, const std::string& name) {
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kInput && attr_string(n, "name") == name) return &n;
  }
  return nullptr;
}

// A graph attribute from the model file, which may be anything: an integer or a named error.
int64_t graph_int_attr(const Graph& g, const std::string& key, int64_t fallback) {
  const auto it = g.attrs().find(key);
  if (it == g.attrs().end()) return fallback;
  const auto* value = std::get_if<int64_t>(&it->second);
  if (value == nullptr) throw InputError("graph attribute '" + key + "' must be an integer");
  return *value;
}

}  // namespace

void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs) {
  const Node* positions = find_input(graph, "position_ids");
  if (positions == nullptr || inputs.count("position_ids")) return;
  const int64_t image_token = graph_int_attr(graph, "image_token_id", -1);
  const int64_t merge = std::max<int64_t>(1, graph_int_attr(graph, "spatial_merge_size", 2));
  HostTensor ids = position_ids_for(inputs, static_cast<int64_t>(positions->type.dims.size()), image_token, merge);
  inputs["position_ids"] = std::move(ids);
}

}  // namespace loopvla
