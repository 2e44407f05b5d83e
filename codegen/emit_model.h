// The model-specific sources of a generated runtime, and only those: model.cpp (the model's
// named dimensions, tensor tables, weights struct and binding, and the forward pass as plain calls
// into the runtime kernels, the loop as a C++ loop whose halting rule breaks it) and policy.h
// (this model's constants and the fields of its inputs and outputs). Everything the same for every
// model (the handle, errors, recipe parsing, the C API) is runtime/policy_api.{h,cpp}.
#pragma once

#include <cstdint>
#include <string>

#include "codegen/codegen.h"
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
  std::optional<FrameInput> frames;  // camera frames preprocessed in the runtime, feeding pixel_values
  std::string extra_macros;          // more policy.h constants (the instruction's: instruction_macros)
};

ModelSources emit_model(const Graph& graph, const WeightsLayout& layout, const std::map<ValueId, ConstantUse>& uses,
                        const EmitOptions& options);

}  // namespace loopvla::codegen
