// Opens any model the toolchain reads as a graph: an HF checkpoint directory (the decoder graph is
// built on the fly) or a safetensors file the toolchain wrote (its graph is in the metadata).
#pragma once

#include <string>

#include "graph/ir.h"
#include "runtime/positions.h"

namespace loopvla {

struct LoadOptions {
  int64_t seq_bound = 0;  // HF directories: 0 means max_position_embeddings
  // HF directories: the images' grids (image_grid_thw): the vision tower is built for them. A
  // model file's tower (if any) was built for its grids at conversion.
  std::vector<ImageGrid> image_grids;
};

Graph load_graph(const std::string& path, const LoadOptions& options = {});

}  // namespace loopvla
