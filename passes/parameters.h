// Parameters of a model, counted on its graph so that optimization does not change them: a fused
// weight holds the elements of its parts, a quantized weight counts the elements it dequantizes to.
// What passes add that was never learned is counted apart: folded constant tables (RoPE cos/sin,
// loop-index encodings) and quantization scales.
#pragma once

#include <cstdint>

#include "graph/ir.h"

namespace loopvla {

struct ParameterCount {
  int64_t learned = 0;
  int64_t constants = 0;            // tables fold_constants computed from the graph's attributes
  int64_t quantization_scales = 0;  // per-row or per-group scales of quantized weights
};

ParameterCount count_parameters(const Graph& graph);

}  // namespace loopvla
