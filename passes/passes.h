// The graph passes, each a function Graph& -> void.
#pragma once

#include "graph/ir.h"

namespace loopvla {

// Removes nodes whose values reach no output (inputs stay: they are the model's interface), and
// weights no node uses any more from the weight table.
void eliminate_dead_code(Graph& graph);

}  // namespace loopvla
