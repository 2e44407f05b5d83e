#include "importer/starvla_checkpoint.h"

#include <filesystem>

#include "runtime/dtype.h"
#include "runtime/error.h"

namespace loopvla {
namespace fs = std::filesystem;
namespace {

bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

// "a.b.weight" -> ("a.b", ".weight")
std::pair<std::string, std::string> split_parameter(const std::string& name) {
  const size_t dot = name.rfind('.');
  return dot == std::string::npos ? std::pair{name, std::string()} : std::pair{name.substr(0, dot), name.substr(dot)};
}

const char* const kLanguage = "qwen_vl_interface.model.model.language_model.";
const char* const kVisual = "qwen_vl_interface.model.model.visual.";
const char* const kLmHead = "qwen_vl_interface.model.lm_head.weight";
const char* const kTeacher = "qwen_vl_interface.teacher_model.";

// A head parameter's loopvla name, or "" when `name` is not a head parameter.
std::string head_name(const std::string& name) {
  const auto [module, parameter] = split_parameter(name);
  const std::string halting = std::string(kLanguage) + "halting_projector.";
  if (starts_with(module, halting)) {
    const std::string index = module.substr(halting.size());
    if (index == "0") return "heads.sufficiency.fc1" + parameter;
    if (index == "1") return "heads.sufficiency.norm" + parameter;
    if (index == "3") return "heads.sufficiency.fc2" + parameter;
    return "heads.sufficiency.unknown_" + index + parameter;  // reported as unexpected by the head check
  }
  const std::string action = "action_model.model.";
  if (!starts_with(module, action)) return "";
  const std::string m = module.substr(action.size());
  if (m == "layer_norm1") return "heads.action.in_norm" + parameter;
  if (m == "fc1") return "heads.action.in_proj" + parameter;
  if (m == "layer_norm2") return "heads.action.out_norm" + parameter;
  if (m == "fc2") return "heads.action.out_proj" + parameter;
  const std::string blocks = "mlp_resnet_blocks.";
  if (starts_with(m, blocks)) {
    const std::string rest = m.substr(blocks.size());  // "B.ffn.0"
    const size_t dot = rest.find('.');
    const std::string block = rest.substr(0, dot), layer = dot == std::string::npos ? "" : rest.substr(dot + 1);
    if (layer == "ffn.0") return "heads.action.blocks." + block + ".norm" + parameter;
    if (layer == "ffn.1") return "heads.action.blocks." + block + ".proj" + parameter;
  }
  return "heads.action.unknown_" + m + parameter;
}

// A decoder or vision tensor's HF name, or "" when `name` is neither.
std::string hf_name(const std::string& name) {
  if (starts_with(name, kLanguage)) return "model.language_model." + name.substr(std::string(kLanguage).size());
  if (starts_with(name, kVisual)) return "model.visual." + name.substr(std::string(kVisual).size());
  if (name == kLmHead) return "lm_head.weight";
  return "";
}

HostTensor as_f32(const TensorRef& ref) {
  const auto n = static_cast<size_t>(ref.info->element_count());
  std::vector<float> values(n);
  convert_to_f32(ref.info->dtype, ref.bytes().data(), values.data(), n);
  return HostTensor::floats(ref.info->shape, std::move(values));
}

// Rows `ids` of the embedding, one per placeholder occurrence: `count` rows cycling through `ids`
// (8 action positions all read row 146663).
HostTensor embedding_rows(const TensorRef& embed, const std::vector<int64_t>& ids, int64_t count) {
  const int64_t vocab = embed.info->shape[0], hidden = embed.info->shape[1];
  if (ids.empty()) throw InputError("no placeholder ids for the StarVLA tokens");
  for (int64_t id : ids) {
    if (id < 0 || id >= vocab) {
      throw InputError("placeholder token id " + std::to_string(id) + " is outside the checkpoint's vocabulary of " + std::to_string(vocab) +
                       " (StarVLA's ids 146663 and 140000-140002 need a Qwen vocabulary)");
    }
  }
  const size_t row_bytes = static_cast<size_t>(hidden) * dtype_size(embed.info->dtype);
  std::vector<float> values(static_cast<size_t>(count * hidden));
  for (int64_t k = 0; k < count; ++k) {
    const int64_t id = ids[static_cast<size_t>(k) % ids.size()];
    convert_to_f32(embed.info->dtype, embed.bytes().data() + static_cast<size_t>(id) * row_bytes, values.data() + k * hidden, static_cast<size_t>(hidden));
  }
  return HostTensor::floats({count, hidden}, std::move(values));
}

ModelConfig base_config(const std::string& base_dir, int64_t layers) {
  if (!fs::is_directory(base_dir)) throw InputError("--base-model " + base_dir + ": not a directory");
  ModelConfig config = read_hf_config((fs::path(base_dir) / "config.json").string());
  if (config.decoder.num_layers < layers) {
    throw InputError(base_dir + ": the base model has " + std::to_string(config.decoder.num_layers) + " decoder layers, fewer than the run's " + std::to_string(layers));
  }
  config.decoder.num_layers = layers;
  nlohmann::json& text = config.raw.contains("text_config") ? config.raw["text_config"] : config.raw;
  text["num_hidden_layers"] = layers;
  return config;
}

}  // namespace

StarvlaCheckpoint open_starvla_checkpoint(const StarvlaRun& run, const std::string& base_dir, const LoopSpec& spec) {
  const int64_t layers = kStarvlaAnchorLayers + run.config.block_layers;
  ModelConfig config = base_config(base_dir, layers);
  TensorStore store = open_checkpoint_file(run.checkpoint);

  // The heads leave the store first (as f32 tensors), the rest takes HF names.
  std::map<std::string, HostTensor> heads;
  std::vector<std::string> notes;
  for (const auto& [name, ref] : store.tensors()) {
    const std::string head = head_name(name);
    if (!head.empty()) heads[head] = as_f32(ref);
  }
  bool teacher = false;
  store.rename([&](const std::string& name) -> std::string {
    if (!head_name(name).empty()) return "";
    if (starts_with(name, kTeacher)) {
      teacher = true;
      return "";
    }
    const std::string hf = hf_name(name);
    if (hf.empty()) throw InputError(run.checkpoint + ": unexpected tensor '" + name + "' for a StarVLA LoopOFT checkpoint");
    return hf;
  });
  auto decoder = std::make_shared<DecoderCheckpoint>(checkpoint_from_store(run.checkpoint, std::move(config), std::move(store)));
  if (teacher) decoder->notes.push_back("ignored the teacher model's tensors (qwen_vl_interface.teacher_model.*, training only)");
  if (!decoder->config.vision || decoder->vision_tensors.empty()) throw InputError(run.checkpoint + ": no vision tower tensors (qwen_vl_interface.model.model.visual.*)");

  const TensorRef& embed = decoder->weight("model.embed_tokens.weight");
  heads["tokens.action"] = embedding_rows(embed, spec.action_token_ids, spec.action_tokens);
  heads["tokens.sufficiency"] = embedding_rows(embed, spec.sufficiency_token_ids, spec.sufficiency_tokens);
  return {decoder, checked_head_weights(spec, decoder->config.decoder.hidden_size, std::move(heads), run.checkpoint)};
}

}  // namespace loopvla
