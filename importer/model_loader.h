// Opens any model the toolchain reads as a graph: an HF checkpoint directory (the decoder graph is
// built on the fly) or a safetensors file the toolchain wrote (its graph is in the metadata).
#pragma once

#include <string>

#include "graph/ir.h"

namespace loopvla {

struct LoadOptions {
  int64_t seq_bound = 0;  // HF directories: 0 means max_position_embeddings
};

Graph load_graph(const std::string& path, const LoadOptions& options = {});

}  // namespace loopvla
