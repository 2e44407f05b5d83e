// `run --image FILE --instruction TEXT`: camera frames and words to a model's inputs, built the way
// a policy step builds them (the HF processor's pixel_values, the Qwen3-VL prompt with each image's
// pad tokens, the loop model's placeholders placed as its graph says).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "runtime/host_tensor.h"

namespace loopvla {

// pixel_values and image_grid_thw of `image_files`, preprocessed with ASSETS_DIR's
// preprocessor_config.json (a Hugging Face model directory).
std::map<std::string, HostTensor> image_file_inputs(const std::string& assets_dir, const std::vector<std::string>& image_files);

// input_ids [S] of the Qwen3-VL prompt for `instruction` with ASSETS_DIR's tokenizer.json: one
// vision block per row of `image_grid_thw` (null: no images) holding t·h·w / merge² pad tokens,
// then, for a loop model, its action and sufficiency placeholders (their ids and counts read from
// the graph's token_positions nodes). Throws InputError naming what is wrong.
HostTensor instruction_input_ids(const Graph& graph, const std::string& assets_dir, const std::string& instruction,
                                 const HostTensor* image_grid_thw);

}  // namespace loopvla
