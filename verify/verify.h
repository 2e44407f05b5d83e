// `loopvla verify A B`: runs two stages of a model on the same inputs and proves (or refutes) that
// their numbers agree: every shared output, per loop iteration for loop models (candidate actions,
// s, p, remaining, selected iteration, iterations run) and, with mark_all, every layer in execution
// order with the first divergence named.
#pragma once

#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "runtime/preprocess/image_preprocess.h"
#include "verify/compare.h"

namespace loopvla {

struct VerifyOptions {
  std::string inputs_path;     // a safetensors file of inputs, or
  bool random_inputs = false;  // seeded random inputs valid for both models (saved for replay)
  uint64_t seed = 0;
  int64_t seq_len = 32;        // prompt tokens of random inputs (placeholders are added)
  std::string save_inputs;     // where random inputs go (default: the temp dir)
  Tolerance tolerance;
  bool mark_all = false;
  bool fail_fast = false;
  std::string recipe;          // overrides both models' halting recipe
  std::string plot_dir;        // PNG charts
  int threads = 0;             // the kernels' thread count on each side, interpreter or generated runtime (0: the default); results do not depend on it
  // Inputs holding camera frames (`frames` [views, H, W, 3], 0..255): a model side gets them as
  // pixel_values and image_grid_thw through this image processor; a generated runtime gets the
  // frames and preprocesses them itself.
  std::optional<PreprocessorConfig> preprocessor;
};

struct VerifyResult {
  bool passed = false;
  std::string text;                  // the human-readable report
  nlohmann::ordered_json report;     // the same figures, machine-readable
};

// Throws InputError when a model or the inputs cannot be used.
VerifyResult verify_models(const std::string& a, const std::string& b, const VerifyOptions& options);

}  // namespace loopvla
