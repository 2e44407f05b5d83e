#include "pipeline/synth.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <vector>

#include "importer/seeded_values.h"
#include "runtime/io/atomic_file.h"
#include "runtime/io/safetensors_writer.h"
#include "importer/tensor_table.h"
#include "importer/vision_graph.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"

namespace loopvla {
namespace {

DecoderConfig base_decoder(Architecture arch) {
  DecoderConfig c;
  c.architecture = arch;
  c.qk_norm = arch == Architecture::kQwen3 || arch == Architecture::kQwen3VL;
  c.qkv_bias = arch == Architecture::kQwen2;
  c.model_type = arch == Architecture::kQwen3 ? "qwen3" : arch == Architecture::kQwen2 ? "qwen2"
               : arch == Architecture::kLlama ? "llama" : "qwen3_vl_text";
  return c;
}

Architecture parse_arch_flag(const std::string& arch) {
  if (arch == "qwen3") return Architecture::kQwen3;
  if (arch == "qwen2") return Architecture::kQwen2;
  if (arch == "llama") return Architecture::kLlama;
  if (arch == "qwen3-vl") return Architecture::kQwen3VL;
  throw InputError("--arch '" + arch + "' is not one of qwen3, qwen2, llama, qwen3-vl");
}

// The vision tower of each preset: Qwen3-VL-2B-Instruct's real one, and proportionate small ones
// (head_dim 16, a 4x4 or 8x8 position grid) so tests run the same ops in milliseconds.
nlohmann::json preset_vision(const std::string& preset, int64_t out_hidden) {
  nlohmann::json v = {{"model_type", "qwen3_vl"}, {"depth", 24}, {"hidden_size", 1024}, {"intermediate_size", 4096},
                      {"num_heads", 16}, {"out_hidden_size", out_hidden}, {"patch_size", 16}, {"spatial_merge_size", 2},
                      {"temporal_patch_size", 2}, {"in_channels", 3}, {"num_position_embeddings", 2304},
                      {"deepstack_visual_indexes", {5, 11, 17}}, {"hidden_act", "gelu_pytorch_tanh"}};
  if (preset == "tiny") {
    v.update({{"depth", 3}, {"hidden_size", 32}, {"intermediate_size", 64}, {"num_heads", 2}, {"patch_size", 4},
              {"num_position_embeddings", 16}, {"deepstack_visual_indexes", {0, 2}}});
  } else if (preset == "small") {
    v.update({{"depth", 4}, {"hidden_size", 64}, {"intermediate_size", 128}, {"num_heads", 4}, {"patch_size", 8},
              {"num_position_embeddings", 64}, {"deepstack_visual_indexes", {1, 2, 3}}});
  }
  return v;
}

void apply_mrope_defaults(ModelConfig& model) {
  DecoderConfig& c = model.decoder;
  const int64_t pairs = c.head_dim / 2;
  // Same proportions as Qwen3-VL's [24, 20, 20] of 64 pairs.
  const int64_t h = pairs * 20 / 64;
  c.rope.mrope_section = {pairs - 2 * h, h, h};
  c.rope.mrope_interleaved = true;
  model.image_token_id = c.vocab_size - 3;
  model.video_token_id = c.vocab_size - 2;
  model.vision_start_token_id = c.vocab_size - 4;
}

// Scale of a tensor's values: linear weights ~ 1/sqrt(fan_in) keep activations O(1) through the
// stack; norms sit near 1 so per-channel scaling is exercised; biases and embeddings are O(0.1-1).
ValueScale value_scale(const TensorSpec& spec) {
  const std::string& n = spec.name;
  if (n.find("norm") != std::string::npos) return {1.0f, 0.2f};
  if (n.size() > 5 && n.compare(n.size() - 5, 5, ".bias") == 0) return {0.0f, 0.2f};
  if (spec.group == TensorGroup::kEmbedding) return {0.0f, 1.0f};
  const float fan_in = static_cast<float>(element_count(spec.shape) / spec.shape.front());  // a Conv3d's too
  return {0.0f, std::sqrt(3.0f / fan_in)};
}

}  // namespace

ModelConfig synth_preset_config(const std::string& preset, const std::string& arch, int64_t layers) {
  ModelConfig model;
  Architecture architecture = Architecture::kQwen3;
  if (preset == "qwen3-vl-2b") architecture = Architecture::kQwen3VL;
  else if (preset != "tiny" && preset != "small") throw InputError("--preset '" + preset + "' is not one of tiny, small, qwen3-vl-2b");
  if (!arch.empty()) architecture = parse_arch_flag(arch);
  if (layers < 0) throw InputError("--layers must be at least 1 (0 keeps the preset's count)");

  DecoderConfig& c = model.decoder = base_decoder(architecture);
  if (preset == "tiny") {
    c.hidden_size = 64; c.num_layers = 4; c.num_heads = 4; c.num_kv_heads = 2; c.head_dim = 16;
    c.intermediate_size = 128; c.vocab_size = 256; c.max_positions = 1024;
  } else if (preset == "small") {
    c.hidden_size = 256; c.num_layers = 8; c.num_heads = 8; c.num_kv_heads = 2; c.head_dim = 64;
    c.intermediate_size = 768; c.vocab_size = 1024; c.max_positions = 4096;
  } else {
    c.hidden_size = 2048; c.num_layers = 28; c.num_heads = 16; c.num_kv_heads = 8; c.head_dim = 128;
    c.intermediate_size = 6144; c.vocab_size = 151936; c.max_positions = 262144;
  }
  if (layers > 0) c.num_layers = layers;
  c.rms_norm_eps = 1e-6;
  c.rope.theta = preset == "qwen3-vl-2b" ? 5e6 : 1e6;
  c.tie_word_embeddings = architecture != Architecture::kQwen2;
  if (architecture == Architecture::kQwen3VL) {
    if (preset == "qwen3-vl-2b") {
      c.rope.mrope_section = {24, 20, 20};
      c.rope.mrope_interleaved = true;
      model.image_token_id = 151655;
      model.video_token_id = 151656;
      model.vision_start_token_id = 151652;
    } else {
      apply_mrope_defaults(model);
    }
    model.vision = parse_vision_config(preset_vision(preset, c.hidden_size), "synth: vision_config");
  }
  return model;
}

void write_synthetic_checkpoint(const ModelConfig& config, const SynthOptions& options, const std::string& directory) {
  if (options.dtype != DType::kBF16 && options.dtype != DType::kF16 && options.dtype != DType::kF32) {
    throw InputError("--dtype must be bf16, f16 or f32");
  }
  std::error_code ec;
  std::filesystem::create_directories(directory, ec);
  if (ec) throw InputError(directory + ": cannot create directory: " + ec.message());

  std::vector<TensorToWrite> tensors;
  std::vector<TensorSpec> specs = decoder_tensor_table(config.decoder);
  if (config.vision) {
    const std::vector<TensorSpec> vision = vision_tensor_table(*config.vision);
    specs.insert(specs.end(), vision.begin(), vision.end());
  }
  for (const TensorSpec& spec : specs) {
    if (!spec.required) continue;  // tied lm_head is not stored
    tensors.push_back({spec.hf_name, options.dtype, spec.shape, [spec, options](const ByteSink& sink) {
                         produce_seeded_values(spec.name, element_count(spec.shape), value_scale(spec), options.dtype, options.seed, sink);
                       }});
  }
  // Weights first, config last: a directory with a config.json is a complete checkpoint.
  write_safetensors((std::filesystem::path(directory) / "model.safetensors").string(), std::move(tensors),
                    {{"format", "pt"}, {"loopvla.synth", "seed=" + std::to_string(options.seed)}});
  write_text_file((std::filesystem::path(directory) / "config.json").string(), to_hf_config(config).dump(1) + "\n");
}

}  // namespace loopvla
