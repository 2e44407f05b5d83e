// `run --image FILE --instruction TEXT`: camera frames and words to a model's inputs, built the way
// a policy step builds them (the HF processor's pixel_values, the Qwen3-VL prompt with each image's
// pad tokens, the loop model's placeholders placed as its graph says), and a StarVLA policy's
// actions un-normalized as its evaluation client does.
#pragma once

#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "graph/ir.h"
#include "importer/model_file.h"
#include "runtime/host_tensor.h"

namespace loopvla {

// What a policy's inputs are prepared from: tokenizer.json and preprocessor_config.json (a model
// file's own assets, or an HF directory's) and, for a StarVLA policy, its prompt and action
// statistics (loopvla.config "starvla", pipeline/convert.h).
struct PolicyAssets {
  ModelAssets files;
  std::string origin;                          // where the files came from, for errors
  nlohmann::json starvla = nlohmann::json();   // null unless a StarVLA policy
};

// `assets_dir` non-empty: that HF directory's files; else MODEL's own (a directory's files, or the
// assets a model file carries). The StarVLA recipe always comes from MODEL's loopvla.config.
PolicyAssets policy_assets(const std::string& model, const std::string& assets_dir);

// pixel_values and image_grid_thw of `image_files`, preprocessed with the assets'
// preprocessor_config.json.
std::map<std::string, HostTensor> image_file_inputs(const PolicyAssets& assets, const std::vector<std::string>& image_files);

// input_ids [S] of the Qwen3-VL prompt for `instruction` with the assets' tokenizer.json: one
// vision block per row of `image_grid_thw` (null: no images) holding t·h·w / merge² pad tokens,
// then, for a loop model, its action and sufficiency placeholders (their ids and counts read from
// the graph's token_positions nodes). A StarVLA policy's text is its CoT prompt around the
// instruction and the action suffix with its 🔍 placeholders, as LoopOFT.predict_action builds it.
// Throws InputError naming what is wrong.
HostTensor instruction_input_ids(const Graph& graph, const PolicyAssets& assets, const std::string& instruction, const HostTensor* image_grid_thw);

// StarVLA: the text LoopOFT feeds the chat template for `instruction`.
std::string starvla_prompt_text(const nlohmann::json& starvla, const std::string& instruction);

// StarVLA policies: adds normalized_actions [chunk, J] (the selected chunk, `action`) and
// unnormalized_actions [chunk, J] (the LIBERO client's rule: clip to [-1, 1], the last dimension
// thresholded at 0.5 to {0, 1}, masked dimensions 0.5 (a + 1)(max - min) + min). Others: nothing.
void add_starvla_outputs(const PolicyAssets& assets, std::map<std::string, HostTensor>& outputs);

}  // namespace loopvla
