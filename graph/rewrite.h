// The one toolkit passes edit graphs with: walking blocks (into loop bodies), the users of a value,
// replacing uses, placing nodes before or after others, and making typed nodes. Every node a pass
// or builder creates goes through make_node / add_typed_node, so its type comes from the op's
// typing rule (graph/type_rules.h) and a rule violation is caught where it is made.
#pragma once

#include <functional>
#include <map>
#include <set>
#include <span>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla {

// One node where it sits: its block (the top block or a loop body), its index there and the
// innermost loop around it (kNoValue at top level).
struct NodeSite {
  std::vector<ValueId>& block;
  size_t index;
  ValueId loop;
  ValueId id() const { return block[index]; }
};

// Every node in execution order, a loop's body right after the loop node. `fn` may edit nodes but
// not the blocks being walked: collect first, rewrite after.
void for_each_site(Graph& graph, const std::function<void(const NodeSite&)>& fn);
void for_each_node(const Graph& graph, const std::function<void(ValueId)>& fn);
// The same, with the innermost loop around each node (kNoValue at top level).
void for_each_node_with_loop(const Graph& graph, const std::function<void(ValueId id, ValueId loop)>& fn);
// The placeholder ids and count of the token_positions node named `name` (attach_heads names them
// place.action_positions / place.sufficiency_positions); empty ids when there is none.
struct TokenPlaceholders {
  std::vector<int64_t> ids;
  int64_t count = 0;
};
TokenPlaceholders token_placeholders(const Graph& graph, const std::string& name);
// Every block (top first, then each loop body after its enclosing block), the same restriction.
void for_each_block(Graph& graph, const std::function<void(std::vector<ValueId>& block)>& fn);

// Who reads each value: the nodes (in any block) with it among their operands, once per operand
// slot, and kNoValue for each graph output it is.
class Users {
 public:
  explicit Users(const Graph& graph);
  const std::vector<ValueId>& of(ValueId value) const;
  bool only_user_is(ValueId value, ValueId user) const { return of(value) == std::vector<ValueId>{user}; }

 private:
  std::map<ValueId, std::vector<ValueId>> users_;
};

// Every operand (in every block) and graph output `from` becomes `to`, except operands of the
// nodes in `keep`.
void replace_all_uses(Graph& graph, ValueId from, ValueId to, const std::set<ValueId>& keep = {});

// Places `ids` right before / after `anchor` in `block` (std::logic_error if it is not there).
void insert_before(std::vector<ValueId>& block, ValueId anchor, std::span<const ValueId> ids);
void insert_after(std::vector<ValueId>& block, ValueId anchor, std::span<const ValueId> ids);

// Adds `node` to the arena with the type its rule derives (InputError naming the node when the
// rule is broken) and returns its id; it is in no block until placed.
ValueId add_typed_node(Graph& graph, Node node);
ValueId make_node(Graph& graph, OpKind kind, std::vector<ValueId> operands, Attributes attrs = {}, std::string name = "");

// A loop over `carried` with an empty body: its region's arguments (carried values, then the
// iteration index) are made; the caller fills region->nodes, ending with a yield.
ValueId make_loop(Graph& graph, const std::vector<ValueId>& carried, int64_t bound, Attributes attrs, std::string name);

}  // namespace loopvla
