#include "graph/builder.h"

#include <algorithm>

#include "graph/rewrite.h"
#include "runtime/error.h"

namespace loopvla {

GraphBuilder::GraphBuilder(Graph& graph) : g_(graph) {
  frames_.push_back({&g_.top(), -1, kNoValue});
  for (ValueId id : g_.top()) {
    if (g_.node(id).kind == OpKind::kWeight) weight_nodes_[attr_string(g_.node(id), "name")] = id;
  }
}

ValueId GraphBuilder::append(Node node) {
  const ValueId id = add_typed_node(g_, std::move(node));
  place(id);
  return id;
}

void GraphBuilder::place(ValueId id) {
  if (frames_.size() == 1) return place_top(id);
  frames_.back().block->push_back(id);
}

// A weight first defined after a loop must move before it once the loop's body uses it.
void GraphBuilder::hoist_before_open_loop(ValueId weight) {
  if (frames_.size() == 1) return;
  auto& top = g_.top();
  const auto loop_at = std::find(top.begin(), top.end(), frames_[1].loop);
  const auto weight_at = std::find(top.begin(), top.end(), weight);
  if (loop_at == top.end() || weight_at == top.end() || weight_at < loop_at) return;
  top.erase(weight_at);
  top.insert(std::find(top.begin(), top.end(), frames_[1].loop), weight);
}

void GraphBuilder::place_top(ValueId id) {
  Frame& f = frames_.front();
  if (f.insert_at < 0) {
    f.block->push_back(id);
  } else {
    f.block->insert(f.block->begin() + f.insert_at, id);
    ++f.insert_at;
  }
}

void GraphBuilder::insert_after(ValueId anchor) {
  auto& top = g_.top();
  const auto it = std::find(top.begin(), top.end(), anchor);
  if (it == top.end()) throw std::logic_error("insert_after: anchor is not a top-level node");
  frames_.front().insert_at = (it - top.begin()) + 1;
}

void GraphBuilder::append_at_end() { frames_.front().insert_at = -1; }

void GraphBuilder::enter_body(ValueId loop) {
  Region& body = *g_.node(loop).region;
  const ValueId yield = body.nodes.back();
  reopened_yield_operands_ = g_.node(yield).operands;
  body.nodes.pop_back();  // the yield node stays in the arena, unused
  frames_.push_back({&body.nodes, -1, loop});
}

void GraphBuilder::exit_body(const std::vector<ValueId>& extra_yields) {
  std::vector<ValueId> yielded = reopened_yield_operands_;
  yielded.insert(yielded.end(), extra_yields.begin(), extra_yields.end());
  frames_.back().block->push_back(make_node(g_, OpKind::kYield, std::move(yielded)));
  frames_.pop_back();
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
  if (const auto it = weight_nodes_.find(name); it != weight_nodes_.end()) {
    hoist_before_open_loop(it->second);
    return it->second;
  }
  const WeightRef* ref = g_.find_weight(name);
  if (ref == nullptr) throw InputError("graph builder: no weight named '" + name + "'");
  Node n;
  n.kind = OpKind::kWeight;
  n.type = {ref->dtype, ref->shape};
  n.attrs["name"] = name;
  const ValueId id = add_typed_node(g_, std::move(n));
  // Weights live at top level: at the insertion point there, or before the loop being edited
  // (a loop being built is appended later, so the end of the top block is before it).
  if (frames_.size() == 1) {
    place(id);
  } else {
    auto& top = g_.top();
    Frame& outer = frames_.front();
    const auto loop_at = std::find(top.begin(), top.end(), frames_[1].loop);
    if (loop_at == top.end()) {  // a loop under construction: it will be placed at the insertion point
      place_top(id);
    } else {
      const int64_t at = loop_at - top.begin();
      top.insert(loop_at, id);
      if (outer.insert_at > at) ++outer.insert_at;
    }
  }
  weight_nodes_[name] = id;
  return id;
}

ValueId GraphBuilder::op(OpKind kind, std::vector<ValueId> operands, Attributes attrs, std::string name) {
  const ValueId id = make_node(g_, kind, std::move(operands), std::move(attrs), std::move(name));
  place(id);
  return id;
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
  const ValueId id = make_loop(g_, carried, bound, std::move(attrs), std::move(name));
  Region* body = g_.node(id).region.get();
  open_loops_.push_back(id);
  frames_.push_back({&body->nodes, -1, id});
  return body->args;
}

ValueId GraphBuilder::end_loop(const std::vector<ValueId>& yielded) {
  if (open_loops_.empty()) throw std::logic_error("end_loop without begin_loop");
  frames_.back().block->push_back(make_node(g_, OpKind::kYield, yielded));
  frames_.pop_back();
  const ValueId loop = open_loops_.back();
  open_loops_.pop_back();
  place(loop);
  return loop;
}

ValueId GraphBuilder::loop_result(ValueId loop, int64_t index, std::string name) {
  return op(OpKind::kLoopResult, {loop}, {{"index", index}}, std::move(name));
}

void GraphBuilder::mark(ValueId value, const std::string& label) { g_.node(value).attrs["mark"] = label; }

}  // namespace loopvla
