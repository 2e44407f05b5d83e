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

// Runs the float graph on every calibration sample and collects, per weight the quantizer would
// quantize, the rows of its linear's input over every execution (every loop iteration: the
// shared weights see all of them), at most `max_rows` per weight (evenly strided). The file holds
// `input_ids` [samples, S] (or [S]) and optionally anything else the model takes per sample with
// a leading samples dimension.
std::map<std::string, Activations> gather_activations(Graph& graph, const std::string& calibration_path, const QuantizeOptions& options,
                                                      int64_t max_rows = 4096);

// Parses "none", "int8", "int4:g32" (g 32/64/128) into the options. Throws InputError.
void parse_quantize_flag(const std::string& flag, QuantizeOptions& options);

nlohmann::json optimize_model(const std::string& in_path, const std::string& out_path, const OptimizeOptions& options);

}  // namespace loopvla
