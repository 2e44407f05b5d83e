// The activations calibrated quantization fits to (passes/calibrate.h), gathered by running the
// float graph on a calibration set.
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "graph/ir.h"
#include "passes/passes.h"

namespace loopvla {

// Runs the float graph on every calibration sample and collects, per weight the quantizer would
// quantize, the rows of its linear's input over every execution (every loop iteration: the
// shared weights see all of them), at most `max_rows` per weight (evenly strided). The file holds
// `input_ids` [samples, S] (or [S]) and optionally anything else the model takes per sample with
// a leading samples dimension.
std::map<std::string, Activations> gather_activations(Graph& graph, const std::string& calibration_path, const QuantizeOptions& options,
                                                      int64_t max_rows = 4096);

}  // namespace loopvla
