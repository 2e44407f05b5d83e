// IR attributes as runtime kernel parameters: what the interpreter, fold_constants and codegen read
// off an op to call a kernel (graph/ itself knows no kernel types).
#pragma once

#include "graph/ir.h"
#include "runtime/kernels.h"

namespace loopvla {

// The rope op's attributes as kernel parameters (mrope_section included when present).
kernels::RopeParams rope_params_of(const Node& rope, int64_t head_dim);

}  // namespace loopvla
