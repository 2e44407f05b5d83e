#include "interpreter/model_inputs.h"

#include <algorithm>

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

}  // namespace

void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs) {
  const Node* positions = find_input(graph, "position_ids");
  if (positions == nullptr || inputs.count("position_ids")) return;
  const auto token_attr = graph.attrs().find("image_token_id");
  const int64_t image_token = token_attr == graph.attrs().end() ? -1 : std::get<int64_t>(token_attr->second);
  const auto merge_attr = graph.attrs().find("spatial_merge_size");
  const int64_t merge = merge_attr == graph.attrs().end() ? 2 : std::max<int64_t>(1, std::get<int64_t>(merge_attr->second));
  HostTensor ids = position_ids_for(inputs, static_cast<int64_t>(positions->type.dims.size()), image_token, merge);
  inputs["position_ids"] = std::move(ids);
}

}  // namespace loopvla
