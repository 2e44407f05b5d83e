// Well-formedness of a graph, checked between passes: every operand defined before its use in the
// same or an enclosing block (dominance), every node's type equal to what its rule derives, loop
// regions shaped as the rules say, weights present with their declared types, outputs valid.
#pragma once

#include "graph/ir.h"

namespace loopvla {

// Throws InputError describing the first violation.
void verify_graph(const Graph& graph);

}  // namespace loopvla
