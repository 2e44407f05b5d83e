// The model-specific sources of a generated runtime: model.cpp (the forward pass as plain calls
// into the runtime kernels, the loop as a C++ loop whose halting rule breaks it, the C API) and
// policy.h (the C API's declarations with this model's inputs and outputs).
#pragma once

#include <cstdint>
#include <string>

#include "codegen/weights_layout.h"
#include "graph/ir.h"

namespace loopvla::codegen {

struct ModelSources {
  std::string model_cpp;
  std::string policy_h;
};

struct EmitOptions {
  int64_t max_seq_len = 0;  // S bound of the generated code (the arena is planned for it)
  std::string source;       // what the model was generated from, for the header comment
};

ModelSources emit_model(const Graph& graph, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses,
                        const EmitOptions& options);

}  // namespace loopvla::codegen
