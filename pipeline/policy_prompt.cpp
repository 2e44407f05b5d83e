#include "pipeline/policy_prompt.h"

#include <algorithm>
#include <filesystem>
#include <optional>

#include "graph/rewrite.h"
#include "importer/json_file.h"
#include "runtime/preprocess/image_file.h"
#include "pipeline/preprocess.h"
#include "runtime/io/safetensors.h"
#include "runtime/io/tensor_io.h"
#include "runtime/error.h"
#include "runtime/tokenizer/qwen3_vl_prompt.h"

namespace loopvla {
namespace {

// The placeholders attach_heads placed (none for a model without heads), as the prompt takes them.
tokenizer::Placeholders placeholders_of(const Graph& graph, const std::string& name) {
  const TokenPlaceholders p = token_placeholders(graph, name);
  return {p.ids, p.count};
}

std::vector<int64_t> image_pad_counts(const HostTensor& grid_thw, int64_t merge) {
  if (grid_thw.shape.size() != 2 || grid_thw.shape[1] != 3) throw InputError("image_grid_thw must be [images, 3]");
  std::vector<int64_t> pads;
  for (int64_t i = 0; i < grid_thw.shape[0]; ++i) {
    const int64_t t = grid_thw.i64[static_cast<size_t>(3 * i)], h = grid_thw.i64[static_cast<size_t>(3 * i + 1)],
                  w = grid_thw.i64[static_cast<size_t>(3 * i + 2)];
    if (t <= 0 || h % merge != 0 || w % merge != 0) {
      throw InputError("image_grid_thw row " + std::to_string(i) + ": grid sides must be multiples of the merge size " + std::to_string(merge));
    }
    pads.push_back(t * h * w / (merge * merge));
  }
  return pads;
}

// A model file's StarVLA recipe (loopvla.config "starvla"); null when it has none.
nlohmann::json starvla_recipe(const SafetensorsFile& file) {
  const auto config = file.metadata().find("loopvla.config");
  if (config == file.metadata().end()) return nullptr;
  const nlohmann::json parsed = parse_json_text(config->second, file.path() + ": loopvla.config");
  return parsed.contains("starvla") ? parsed["starvla"] : nlohmann::json();
}

const std::string& asset(const PolicyAssets& assets, const char* name) {
  const auto it = assets.files.find(name);
  if (it == assets.files.end()) {
    throw InputError(assets.origin + ": no " + name + " (give --assets HF_DIR, or convert the model from a directory that has it)");
  }
  return it->second;
}

}  // namespace

PolicyAssets policy_assets(const std::string& model, const std::string& assets_dir) {
  PolicyAssets assets;
  if (!assets_dir.empty() && !std::filesystem::is_directory(assets_dir)) throw InputError("--assets " + assets_dir + ": not a directory");
  // A model file's header (its metadata holds the assets and the recipe) is read once.
  const bool model_file = !std::filesystem::is_directory(model) && std::filesystem::exists(model);
  const std::optional<SafetensorsFile> file = model_file ? std::optional<SafetensorsFile>(std::in_place, model) : std::nullopt;
  if (file) assets.starvla = starvla_recipe(*file);
  assets.origin = assets_dir.empty() ? model : assets_dir;
  if (!assets_dir.empty()) assets.files = hf_directory_assets(assets_dir);
  else if (file) assets.files = model_file_assets(*file);
  else if (std::filesystem::is_directory(model)) assets.files = hf_directory_assets(model);
  return assets;
}

std::map<std::string, HostTensor> image_file_inputs(const PolicyAssets& assets, const std::vector<std::string>& image_files) {
  const PreprocessorConfig config = parse_preprocessor_config(asset(assets, "preprocessor_config.json"), assets.origin + ": preprocessor_config.json");
  std::vector<RgbImage> images;
  for (const std::string& path : image_files) images.push_back(read_image_file(path));
  return preprocess_tensors(config, images);
}

std::string starvla_prompt_text(const nlohmann::json& starvla, const std::string& instruction) {
  const nlohmann::json& prompt = starvla.at("prompt");
  std::string text = prompt.at("cot_prompt").get<std::string>();
  const std::string key = "{instruction}";
  const std::string wrapped = instruction + prompt.at("instruction_suffix").get<std::string>();
  // Python's str.replace: every occurrence.
  for (size_t at = text.find(key); at != std::string::npos; at = text.find(key, at + wrapped.size())) text.replace(at, key.size(), wrapped);
  return text;
}

HostTensor instruction_input_ids(const Graph& graph, const PolicyAssets& assets, const std::string& instruction, const HostTensor* image_grid_thw) {
  const tokenizer::Tokenizer words = tokenizer::Tokenizer::from_json(asset(assets, "tokenizer.json"), assets.origin + ": tokenizer.json");
  tokenizer::PolicyPrompt prompt;
  if (image_grid_thw != nullptr) {
    const PreprocessorConfig pre = parse_preprocessor_config(asset(assets, "preprocessor_config.json"), assets.origin + ": preprocessor_config.json");
    prompt.image_pads = image_pad_counts(*image_grid_thw, pre.merge_size);
  }
  prompt.action = placeholders_of(graph, "place.action_positions");
  prompt.sufficiency = placeholders_of(graph, "place.sufficiency_positions");
  const std::string text = assets.starvla.is_null() ? instruction : starvla_prompt_text(assets.starvla, instruction);
  const std::vector<int32_t> ids = tokenizer::policy_input_ids(words, text, prompt);
  return HostTensor::ints({static_cast<int64_t>(ids.size())}, std::vector<int64_t>(ids.begin(), ids.end()));
}

void add_starvla_outputs(const PolicyAssets& assets, std::map<std::string, HostTensor>& outputs) {
  if (assets.starvla.is_null()) return;
  const auto action = outputs.find("action");
  if (action == outputs.end()) return;
  const nlohmann::json& stats = assets.starvla.at("action_statistics");
  const auto low = stats.at("min").get<std::vector<double>>(), high = stats.at("max").get<std::vector<double>>();
  const auto mask = stats.at("mask").get<std::vector<bool>>();
  const HostTensor& a = action->second;
  const size_t dims = low.size();
  if (a.shape.size() != 2 || a.shape[1] != static_cast<int64_t>(dims)) throw InputError("action has shape " + shape_string(a.shape) + "; the statistics have " + std::to_string(dims) + " dimensions");
  HostTensor out = a;
  for (size_t i = 0; i < out.f32.size(); ++i) {
    const size_t d = i % dims;
    // float32 as the client's numpy arrays (np.clip on the float32 model output, float64 statistics).
    double v = std::clamp(static_cast<double>(a.f32[i]), -1.0, 1.0);
    if (d == dims - 1) v = v < 0.5 ? 0.0 : 1.0;
    if (mask[d]) v = 0.5 * (v + 1.0) * (high[d] - low[d]) + low[d];
    out.f32[i] = static_cast<float>(v);
  }
  outputs["normalized_actions"] = a;
  outputs["unnormalized_actions"] = std::move(out);
}

}  // namespace loopvla
