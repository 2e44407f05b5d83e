#include "graph/builder.h"

#include "graph/type_rules.h"
#include "runtime/error.h"

namespace loopvla {

GraphBuilder::GraphBuilder(Graph& graph) : g_(graph) {
  blocks_.push_back(&g_.top());
  for (ValueId id : g_.top()) {
    if (g_.node(id).kind == OpKind::kWeight) weight_nodes_[attr_string(g_.node(id), "name")] = id;
  }
}

ValueId GraphBuilder::append(Node node) {
  node.type = infer_type(g_, node);
  const ValueId id = g_.add_node(std::move(node));
  blocks_.back()->push_back(id);
  return id;
}

ValueId GraphBuilder::input(const std::string& name, Type type) {
  Node n;
  n.kind = OpKind::kInput;
  n.type = std::move(type);
  n.attrs["name"] = name;
  n.name = name;
  return append(std::move(n));
}

ValueId GraphBuilder::weight(const std::string& name) {
  if (const auto it = weight_nodes_.find(name); it != weight_nodes_.end()) return it->second;
  const WeightRef* ref = g_.find_weight(name);
  if (ref == nullptr) throw InputError("graph builder: no weight named '" + name + "'");
  Node n;
  n.kind = OpKind::kWeight;
  n.type = {ref->dtype, ref->shape};
  n.attrs["name"] = name;
  const ValueId id = g_.add_node(std::move(n));
  g_.top().push_back(id);  // weights live at top level, before any loop being built
  weight_nodes_[name] = id;
  return id;
}

ValueId GraphBuilder::op(OpKind kind, std::vector<ValueId> operands, Attributes attrs, std::string name) {
  Node n;
  n.kind = kind;
  n.operands = std::move(operands);
  n.attrs = std::move(attrs);
  n.name = std::move(name);
  return append(std::move(n));
}

ValueId GraphBuilder::embed(ValueId table, ValueId ids, std::string name) { return op(OpKind::kEmbed, {table, ids}, {}, std::move(name)); }

ValueId GraphBuilder::rms_norm(ValueId x, ValueId gamma, double eps, std::string name) {
  return op(OpKind::kRmsNorm, {x, gamma}, {{"eps", eps}}, std::move(name));
}

ValueId GraphBuilder::linear(ValueId x, ValueId w, ValueId bias, std::string name) {
  std::vector<ValueId> operands = {x, w};
  if (bias != kNoValue) operands.push_back(bias);
  return op(OpKind::kLinear, std::move(operands), {}, std::move(name));
}

ValueId GraphBuilder::add(ValueId a, ValueId b, std::string name) { return op(OpKind::kAdd, {a, b}, {}, std::move(name)); }
ValueId GraphBuilder::mul(ValueId a, ValueId b, std::string name) { return op(OpKind::kMul, {a, b}, {}, std::move(name)); }

ValueId GraphBuilder::reshape(ValueId x, std::vector<int64_t> shape, std::string name) {
  return op(OpKind::kReshape, {x}, {{"shape", std::move(shape)}}, std::move(name));
}

std::vector<ValueId> GraphBuilder::begin_loop(const std::vector<ValueId>& carried, int64_t bound, Attributes attrs, std::string name) {
  Node loop;
  loop.kind = OpKind::kLoop;
  loop.operands = carried;
  loop.attrs = std::move(attrs);
  loop.attrs["bound"] = bound;
  loop.attrs["carried"] = static_cast<int64_t>(carried.size());
  loop.name = std::move(name);
  loop.type = g_.node(carried.at(0)).type;
  loop.region = std::make_unique<Region>();
  Region* body = loop.region.get();  // heap-allocated: stays put while the arena grows
  const ValueId id = g_.add_node(std::move(loop));
  for (ValueId c : carried) {
    Node arg;
    arg.kind = OpKind::kBlockArg;
    arg.type = g_.node(c).type;
    body->args.push_back(g_.add_node(std::move(arg)));
  }
  Node index;
  index.kind = OpKind::kBlockArg;
  index.type = {DType::kI64, {}};
  body->args.push_back(g_.add_node(std::move(index)));
  open_loops_.push_back(id);
  blocks_.push_back(&body->nodes);
  return body->args;
}

ValueId GraphBuilder::end_loop(const std::vector<ValueId>& yielded) {
  if (open_loops_.empty()) throw std::logic_error("end_loop without begin_loop");
  Node y;
  y.kind = OpKind::kYield;
  y.type = {DType::kBool, {}};
  y.operands = yielded;
  blocks_.back()->push_back(g_.add_node(std::move(y)));
  blocks_.pop_back();
  const ValueId loop = open_loops_.back();
  open_loops_.pop_back();
  blocks_.back()->push_back(loop);
  return loop;
}

ValueId GraphBuilder::loop_result(ValueId loop, int64_t index, std::string name) {
  return op(OpKind::kLoopResult, {loop}, {{"index", index}}, std::move(name));
}

void GraphBuilder::mark(ValueId value, const std::string& label) { g_.node(value).attrs["mark"] = label; }

}  // namespace loopvla
