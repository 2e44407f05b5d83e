// The inputs of a run that the graph can complete by itself.
#pragma once

#include <map>
#include <string>

#include "graph/ir.h"
#include "runtime/host_tensor.h"

namespace loopvla {

// Fills in inputs a user need not give: position_ids (0..S-1, or for M-RoPE the (t, h, w) ids
// computed from the image placeholders in input_ids and image_grid_thw [images, 3], which a
// graph with a vision tower knows: its `image_grids` attribute). Checks the image inputs first:
// pixel_values for a model without a tower, image_grid_thw disagreeing with the tower's grids or
// pixel_values' rows disagreeing with the grids are InputErrors naming both sides.
void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs);

}  // namespace loopvla
