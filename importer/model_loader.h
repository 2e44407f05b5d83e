// Opens any model the toolchain reads as a graph: an HF checkpoint directory (the decoder graph is
// built on the fly) or a safetensors file the toolchain wrote (its graph is in the metadata).
#pragma once

#include <map>
#include <string>

#include "graph/ir.h"
#include "runtime/host_tensor.h"

namespace loopvla {

struct LoadOptions {
  int64_t seq_bound = 0;  // HF directories: 0 means max_position_embeddings
};

Graph load_graph(const std::string& path, const LoadOptions& options = {});

// Fills in inputs a user need not give: position_ids (0..S-1, or for M-RoPE the (t, h, w) ids
// computed from the image placeholders in input_ids and image_grid_thw [images, 3]).
void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs);

}  // namespace loopvla
