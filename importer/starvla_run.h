// A StarVLA LoopOFT training run, as the authors' trainer writes it (our reading of their code:
// docs/starvla-loopoft.md §4):
//   RUN_DIR/config.yaml               framework.qwenvl.{num_preserved_layers, num_loop, stop_threshold},
//                                     framework.action_model.{action_dim, past/future_action_window_size},
//                                     datasets.vla_data.CoT_prompt
//   RUN_DIR/dataset_statistics.json   {embodiment: {"action": {"min", "max", "mask", ...}, ...}}
//   RUN_DIR/checkpoints/steps_<N>_pytorch_model.pt | steps_<N>_model.safetensors (default: highest N)
// Everything is untrusted: a missing key, a wrong type, L·N or sizes that disagree are InputErrors
// naming the file and the key.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace loopvla {

struct StarvlaRunConfig {
  int64_t block_layers = 0;   // L: framework.qwenvl.num_preserved_layers (loopvla's loop_layers)
  int64_t loops = 0;          // N: framework.qwenvl.num_loop
  double stop_threshold = 0;  // framework.qwenvl.stop_threshold
  std::string cot_prompt;     // datasets.vla_data.CoT_prompt with "{instruction}"; absent: "{instruction}"
  int64_t action_dim = 0;     // framework.action_model.action_dim
  int64_t chunk = 0;          // past_action_window_size + 1 + future_action_window_size
};

// The LIBERO client's un-normalization (model2libero_interface.py): clip to [-1, 1], the gripper
// (last) dimension thresholded at 0.5 to {0, 1}, every dimension whose mask is true mapped by
// 0.5 (a + 1)(max - min) + min.
struct ActionStatistics {
  std::string embodiment;
  std::vector<double> min, max;
  std::vector<bool> mask;  // absent in the file: all true
};

struct StarvlaRun {
  std::string directory;
  std::string checkpoint;  // the checkpoint file chosen
  StarvlaRunConfig config;
  ActionStatistics action_statistics;
};

// True when `dir` looks like a StarVLA run (it holds config.yaml).
bool is_starvla_run(const std::string& dir);

// `checkpoint`: a file to use instead of the highest step (absolute, or relative to the run).
// `embodiment`: the dataset_statistics.json key ("franka" for LIBERO).
StarvlaRun read_starvla_run(const std::string& dir, const std::string& checkpoint, const std::string& embodiment);

// The fixed structure of LoopOFT the code hard-codes: 4 anchors and L·N = 24 block applications.
inline constexpr int64_t kStarvlaAnchorLayers = 4;
inline constexpr int64_t kStarvlaLayerApplications = 24;

}  // namespace loopvla
