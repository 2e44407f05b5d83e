#include "graph/constants.h"

#include "graph/rewrite.h"
#include "runtime/error.h"

namespace loopvla {

ValueId add_constant(Graph& graph, const std::string& name, DType dtype, std::vector<int64_t> shape,
                     std::span<const std::byte> bytes, std::shared_ptr<const void> owner) {
  if (graph.find_weight(name) != nullptr) {
    for (ValueId id : graph.top()) {
      if (graph.node(id).kind == OpKind::kWeight && attr_string(graph.node(id), "name") == name) return id;
    }
  }
  graph.add_weight(name, WeightRef{dtype, shape, bytes, nullptr});
  graph.keep_alive(std::move(owner));
  Node n;
  n.kind = OpKind::kWeight;
  n.type = {dtype, std::move(shape)};
  n.attrs["name"] = name;
  const ValueId id = add_typed_node(graph, std::move(n));
  graph.top().insert(graph.top().begin(), id);
  return id;
}

}  // namespace loopvla
