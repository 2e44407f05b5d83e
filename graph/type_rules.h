// The typing rule of every op: result type from operand types and attributes. Builders use it to
// type new nodes; the verifier re-derives every node's type with it and compares.
#pragma once

#include "graph/ir.h"
#include "runtime/halting.h"

namespace loopvla {

// Throws InputError naming the node when operands or attributes break the op's rule.
// Leaves (input, weight, block_arg) return their declared type after checking it.
Type infer_type(const Graph& graph, const Node& node);

// The types a loop's body must yield for its carried values (the loop's operands).
std::vector<Type> loop_carried_types(const Graph& graph, const Node& loop);

// A halting loop's selection rule from its attributes (`selection`, `absorb_remaining`; absent:
// the paper's argmax without absorption). Throws InputError for an unknown rule.
HaltingSelection loop_selection(const Node& loop);

// Whether a token_positions node takes the last `count` occurrences (attr occurrences = "last")
// rather than requiring exactly `count`.
bool takes_last_occurrences(const Node& token_positions);

}  // namespace loopvla
