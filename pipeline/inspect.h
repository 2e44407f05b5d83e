// `loopvla inspect`: what a checkpoint or safetensors file holds, as JSON (the text form is
// rendered from the same report so the two cannot disagree).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace loopvla {

struct InspectOptions {
  bool check_values = false;  // scan every float tensor for NaN/Inf
  int64_t seq_len = 256;      // loop-form files: the control-step length FLOPs are counted at
  int64_t image_width = 256, image_height = 256;  // checkpoints with a vision tower: its cost for one such image
};

// PATH is an HF checkpoint directory or a single .safetensors file. Throws InputError.
nlohmann::ordered_json inspect_path(const std::string& path, const InspectOptions& options);

std::string render_inspect_text(const nlohmann::ordered_json& report);

}  // namespace loopvla
