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

  // Editing an existing graph: new top-level nodes go right after `anchor` (in order) until
  // append_at_end(); enter_body opens an existing loop's body before its yield, and
  // exit_body(extra) closes it with the old yield's operands plus `extra`.
  void insert_after(ValueId anchor);
  void append_at_end();
  void enter_body(ValueId loop);
  void exit_body(const std::vector<ValueId>& extra_yields);

 private:
  struct Frame {
    std::vector<ValueId>* block;
    int64_t insert_at;  // -1: append
    ValueId loop;       // the loop whose body this is, kNoValue at top level
  };
  ValueId append(Node node);
  void place(ValueId id);      // into the innermost block
  void place_top(ValueId id);  // into the top block at its insertion point
  void hoist_before_open_loop(ValueId weight);

  Graph& g_;
  std::vector<Frame> frames_;  // innermost last
  std::vector<ValueId> open_loops_;
  std::map<std::string, ValueId> weight_nodes_;
  std::vector<ValueId> reopened_yield_operands_;
};

}  // namespace loopvla
