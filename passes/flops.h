// FLOPs of one control step, counted on the graph by each op's FLOP rule (graph/ops.h): 2*M*K*N
// per product with a weight (linear, and fused projections by their stacked weight), 4*Sq*Sk*H*D
// per attention (QK^T and PV; dense, the mask not exploited). Norms and elementwise ops are not
// counted; they are a rounding error next to the matmuls. Fusion therefore never changes the sum.
#pragma once

#include <cstdint>

#include "graph/ir.h"

namespace loopvla {

struct FlopCount {
  double anchors = 0;          // top-level decoder layers ("layers.*")
  double loop_layers = 0;      // one iteration of the loop body's decoder layers
  double heads = 0;            // one iteration of the heads ("heads.*")
  double other = 0;            // everything else (lm_head, top-level extras)
  double vision = 0;           // the vision tower ("vision.*"), once per control step

  double at_iterations(int64_t n) const { return anchors + other + vision + static_cast<double>(n) * (loop_layers + heads); }
};

FlopCount count_flops(const Graph& graph, int64_t seq_len);

}  // namespace loopvla
