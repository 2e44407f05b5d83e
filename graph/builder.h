// Builder helpers: append typed nodes to the current block. Types come from graph/type_rules.h;
// nothing is computed. Weight nodes are created once per name at top level, so a loop body can
// use a weight defined outside it.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla {

class GraphBuilder {
 public:
  explicit GraphBuilder(Graph& graph);

  Graph& graph() { return g_; }

  ValueId input(const std::string& name, Type type);
  ValueId weight(const std::string& name);  // must be in the graph's weight table
  ValueId op(OpKind kind, std::vector<ValueId> operands, Attributes attrs = {}, std::string name = "");

  ValueId embed(ValueId table, ValueId ids, std::string name);
  ValueId rms_norm(ValueId x, ValueId gamma, double eps, std::string name);
  ValueId linear(ValueId x, ValueId w, ValueId bias, std::string name);  // bias may be kNoValue
  ValueId add(ValueId a, ValueId b, std::string name);
  ValueId mul(ValueId a, ValueId b, std::string name);
  ValueId reshape(ValueId x, std::vector<int64_t> shape, std::string name);

  // A loop: begin_loop opens the body (returns its arguments: carried values, then the iteration
  // index); end_loop closes it with the yielded values and appends the loop to the enclosing block.
  std::vector<ValueId> begin_loop(const std::vector<ValueId>& carried, int64_t bound, Attributes attrs, std::string name);
  ValueId end_loop(const std::vector<ValueId>& yielded);
  ValueId loop_result(ValueId loop, int64_t index, std::string name);

  // Marks a value for `--mark all` under the given label.
  void mark(ValueId value, const std::string& label);

 private:
  ValueId append(Node node);

  Graph& g_;
  std::vector<std::vector<ValueId>*> blocks_;  // insertion points, innermost last
  std::vector<ValueId> open_loops_;
  std::map<std::string, ValueId> weight_nodes_;
};

}  // namespace loopvla
