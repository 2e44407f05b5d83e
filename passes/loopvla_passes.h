// The LoopVLA conversion passes over a decoder graph (importer/decoder_graph.h), in order:
//   truncate_layers   keep layers 0..P+L-1, drop the rest (and the lm_head) with their weights
//   loopify           layers P..P+L-1 become the body of one loop of bound N (weights shared)
//   attach_heads      action/sufficiency tokens placed into the sequence, the structured mask,
//                     the OFT action head and the sufficiency head after every iteration, the
//                     remaining-mass halting recipe, and the policy outputs
// Layer i's nodes are the ones named "layers.i.*"; its output is the value marked "layers.i".
#pragma once

#include "graph/ir.h"
#include "passes/loop_spec.h"

namespace loopvla {

void truncate_layers(Graph& graph, int64_t keep);
void loopify(Graph& graph, int64_t first_layer, int64_t layer_count, int64_t iterations);
// The head and token weights (head_tensor_shapes) must already be in the graph's weight table.
void attach_heads(Graph& graph, const LoopSpec& spec);

}  // namespace loopvla
