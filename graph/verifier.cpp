#include "graph/verifier.h"

#include <set>
#include <string>
#include <variant>

#include "graph/ops.h"
#include "graph/type_rules.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

[[noreturn]] void fail(const Graph& g, ValueId id, const std::string& what) {
  const Node& n = g.node(id);
  throw InputError("graph verifier: %" + std::to_string(id) + " " + std::string(op_kind_name(n.kind)) +
                   (n.name.empty() ? "" : " '" + n.name + "'") + ": " + what);
}

class Verifier {
 public:
  explicit Verifier(const Graph& g) : g_(g) {}

  void run() {
    if (g_.seq_bound() < 1) throw InputError("graph verifier: seq_bound must be at least 1");
    verify_graph_attributes();
    std::set<ValueId> scope;
    verify_block(g_.top(), scope, /*in_region=*/false);
    std::set<std::string> names;
    for (const auto& [name, id] : g_.outputs()) {
      if (!names.insert(name).second) throw InputError("graph verifier: output '" + name + "' declared twice");
      if (scope.count(id) == 0) throw InputError("graph verifier: output '" + name + "' refers to a value not defined at top level");
    }
  }

 private:
  void verify_block(const std::vector<ValueId>& nodes, std::set<ValueId>& scope, bool in_region) {
    for (size_t i = 0; i < nodes.size(); ++i) {
      const ValueId id = nodes[i];
      if (id < 0 || static_cast<size_t>(id) >= g_.arena_size()) throw InputError("graph verifier: block lists a value outside the arena");
      if (!placed_.insert(id).second) fail(g_, id, "appears in more than one place");
      const Node& n = g_.node(id);
      for (ValueId op : n.operands) {
        if (scope.count(op) == 0) fail(g_, id, "uses %" + std::to_string(op) + " before it is defined (or from an inner region)");
      }
      if (n.kind == OpKind::kBlockArg) fail(g_, id, "block arguments are declared by their region, not listed as nodes");
      if (n.kind == OpKind::kYield && (!in_region || i + 1 != nodes.size())) fail(g_, id, "yield must end a loop body");
      if (n.kind != OpKind::kLoop && n.region) fail(g_, id, "only loops have regions");
      if (const std::string problem = attribute_problem(n); !problem.empty()) fail(g_, id, problem);
      verify_leaf(id);
      if (n.kind == OpKind::kLoop) verify_loop(id, scope);
      const Type derived = infer_type(g_, n);
      if (n.kind != OpKind::kYield && derived != n.type) {
        fail(g_, id, "declared type " + type_to_string(n.type) + " but the rule gives " + type_to_string(derived));
      }
      scope.insert(id);
    }
    if (in_region && (nodes.empty() || g_.node(nodes.back()).kind != OpKind::kYield)) {
      throw InputError("graph verifier: a loop body must end with yield");
    }
  }

  // Graph attributes with a schema: those the interpreter and code generation act on.
  void verify_graph_attributes() const {
    const auto precision = g_.attrs().find("precision");
    if (precision == g_.attrs().end()) return;
    const auto* name = std::get_if<std::string>(&precision->second);
    if (name == nullptr || (*name != "f32" && *name != "bf16")) {
      throw InputError("graph verifier: graph attribute precision must be \"f32\" or \"bf16\", not " + (name ? "\"" + *name + "\"" : std::string("a number or list")));
    }
  }

  void verify_leaf(ValueId id) {
    const Node& n = g_.node(id);
    if (n.kind == OpKind::kInput) {
      const std::string& name = attr_string(n, "name");
      if (!input_names_.insert(name).second) fail(g_, id, "input '" + name + "' declared twice");
    }
    if (n.kind == OpKind::kWeight) {
      const std::string& name = attr_string(n, "name");
      const WeightRef* w = g_.find_weight(name);
      if (w == nullptr) fail(g_, id, "weight @" + name + " is not in the weight table");
      if (w->dtype != n.type.dtype || w->shape != n.type.dims) {
        fail(g_, id, "declared " + type_to_string(n.type) + " but weight @" + name + " is " + type_to_string({w->dtype, w->shape}));
      }
    }
  }

  // Body sees the enclosing scope plus its own arguments; its values do not escape.
  void verify_loop(ValueId id, const std::set<ValueId>& outer) {
    const Node& loop = g_.node(id);
    if (!loop.region) fail(g_, id, "loop without a body");
    const Region& r = *loop.region;
    const auto carried = loop_carried_types(g_, loop);
    if (r.args.size() != carried.size() + 1) fail(g_, id, "body must take the carried values and the iteration index");
    if (attr_int(loop, "carried") != static_cast<int64_t>(carried.size())) fail(g_, id, "attribute carried does not match the operands");
    std::set<ValueId> inner = outer;
    for (size_t i = 0; i < r.args.size(); ++i) {
      const ValueId a = r.args[i];
      if (g_.node(a).kind != OpKind::kBlockArg) fail(g_, id, "region argument is not a block_arg");
      if (!placed_.insert(a).second) fail(g_, a, "appears in more than one place");
      const Type want = i < carried.size() ? carried[i] : Type{DType::kI64, {}};
      if (g_.node(a).type != want) fail(g_, a, "region argument type " + type_to_string(g_.node(a).type) + " should be " + type_to_string(want));
      inner.insert(a);
    }
    verify_block(r.nodes, inner, /*in_region=*/true);
    const Node& yield = g_.node(r.nodes.back());
    if (yield.operands.size() < carried.size()) fail(g_, id, "yield must give every carried value");
    for (size_t i = 0; i < carried.size(); ++i) {
      if (g_.node(yield.operands[i]).type != carried[i]) fail(g_, id, "yield changes the type of carried value " + std::to_string(i));
    }
  }

  const Graph& g_;
  std::set<ValueId> placed_;
  std::set<std::string> input_names_;
};

}  // namespace

void verify_graph(const Graph& graph) { Verifier(graph).run(); }

}  // namespace loopvla
