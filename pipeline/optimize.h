// `loopvla optimize`: a loop-form file -> an optimized loop-form file (same schema; the optimized
// IR in its metadata). Runs the "optimize" pipeline (passes/pass_manager.h): the optimization
// passes asked for (default: fuse_qkv, fuse_gate_up, fold_norm_gamma, fuse_add_rms_norm,
// fold_constants, cse, dce), then quantize (optional weight-only int8 / int4, calibrated or
// rounded) and plan_memory; with precision bf16, cast_bf16 first (recorded in loopvla.config's
// optimize.precision and in the IR's graph attribute `precision`).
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
  int64_t plan_seq_len = 0;    // the control-step length the memory plan is made for; 0: min(seq_bound, 256)
  std::string calibration;     // int8 or int4: a safetensors file of calibration inputs (passes/calibration_inputs.h)
  std::string precision = "f32";  // f32 | bf16: bf16 adds cast_bf16 (decoder-layer linears computed in bf16) before quantize
};

// Parses "none", "int8", "int4:g32" (g 32/64/128) into the options. Throws InputError.
void parse_quantize_flag(const std::string& flag, QuantizeOptions& options);

nlohmann::json optimize_model(const std::string& in_path, const std::string& out_path, const OptimizeOptions& options);

}  // namespace loopvla
