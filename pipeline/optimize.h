// `loopvla optimize`: a loop-form file -> an optimized loop-form file (same schema; the optimized
// IR in its metadata): the named pass list (default: fuse_qkv, fuse_gate_up, fold_norm_gamma, cse,
// dce), then optional
// weight-only quantization.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "passes/pass_manager.h"
#include "passes/passes.h"

namespace loopvla {

struct OptimizeOptions {
  std::string passes = "default";  // default | none | comma-separated names
  QuantizeOptions quantize;
  PassOptions pass_options;
  int64_t plan_seq_len = 256;  // the control-step length the memory plan is made for
  std::string calibration;     // int4: a safetensors file of calibration inputs (see gather_activations)
};

// Parses "none", "int8", "int4:g32" (g 32/64/128) into the options. Throws InputError.
void parse_quantize_flag(const std::string& flag, QuantizeOptions& options);

nlohmann::json optimize_model(const std::string& in_path, const std::string& out_path, const OptimizeOptions& options);

}  // namespace loopvla
