// Hugging Face config.json -> a typed decoder configuration. Unsupported features are errors that
// name the field, never silently ignored.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace loopvla {

enum class Architecture : uint8_t { kQwen3, kQwen2, kLlama, kQwen3VL, kCount };

inline constexpr const char* kArchitectureNames[] = {
    "Qwen3ForCausalLM", "Qwen2ForCausalLM", "LlamaForCausalLM", "Qwen3VLForConditionalGeneration"};
static_assert(std::size(kArchitectureNames) == static_cast<size_t>(Architecture::kCount));

inline const char* architecture_name(Architecture a) { return kArchitectureNames[static_cast<size_t>(a)]; }
std::optional<Architecture> parse_architecture(const std::string& name);

enum class Activation : uint8_t { kSilu, kGelu, kGeluTanh };
const char* activation_name(Activation a);

struct RopeConfig {
  double theta = 10000.0;
  std::string type = "default";        // default | linear | llama3
  double factor = 1.0;                 // linear, llama3
  double low_freq_factor = 1.0;        // llama3
  double high_freq_factor = 4.0;       // llama3
  int64_t original_max_positions = 8192;  // llama3
  std::vector<int64_t> mrope_section;  // Qwen3-VL: rotary pairs given to t, h, w (sums to head_dim/2)
  bool mrope_interleaved = false;      // Qwen3-VL: t/h/w assigned round-robin over pairs
};

struct DecoderConfig {
  Architecture architecture = Architecture::kLlama;
  std::string model_type;
  int64_t hidden_size = 0;
  int64_t num_layers = 0;
  int64_t num_heads = 0;
  int64_t num_kv_heads = 0;
  int64_t head_dim = 0;            // explicit in config.json or hidden_size / num_heads
  int64_t intermediate_size = 0;
  int64_t vocab_size = 0;
  int64_t max_positions = 0;
  double rms_norm_eps = 1e-6;
  RopeConfig rope;
  bool tie_word_embeddings = false;
  bool qkv_bias = false;           // Qwen2 always; Llama/Qwen3 with attention_bias
  bool o_bias = false;             // Llama/Qwen3 with attention_bias
  bool mlp_bias = false;           // Llama with mlp_bias
  bool qk_norm = false;            // Qwen3, Qwen3-VL: per-head RMSNorm on q and k before RoPE
  Activation activation = Activation::kSilu;
};

// Qwen3-VL's vision_config; absent fields take transformers' Qwen3VLVisionConfig defaults.
struct VisionConfig {
  int64_t depth = 27;
  int64_t hidden_size = 1152;
  int64_t intermediate_size = 4304;
  int64_t num_heads = 16;
  int64_t out_hidden_size = 3584;
  int64_t in_channels = 3;
  int64_t patch_size = 16;
  int64_t temporal_patch_size = 2;
  int64_t spatial_merge_size = 2;
  int64_t num_position_embeddings = 2304;  // a square grid (48 x 48)
  std::vector<int64_t> deepstack_visual_indexes = {8, 16, 24};
  double rope_theta = 10000.0;
  Activation activation = Activation::kGeluTanh;
  nlohmann::json raw;  // the object as read, written back by to_hf_config

  int64_t head_dim() const { return hidden_size / num_heads; }
  int64_t patch_values() const { return in_channels * temporal_patch_size * patch_size * patch_size; }  // one pixel_values row
};

struct ModelConfig {
  DecoderConfig decoder;
  std::optional<VisionConfig> vision;
  std::optional<int64_t> image_token_id;
  std::optional<int64_t> video_token_id;
  std::optional<int64_t> vision_start_token_id;
  nlohmann::json raw;
};

ModelConfig parse_hf_config(const nlohmann::json& config, const std::string& label);
// A Qwen3-VL vision_config object (`label` prefixes the errors, which name the field).
VisionConfig parse_vision_config(const nlohmann::json& vision, const std::string& label);
ModelConfig read_hf_config(const std::string& path);

// The config.json text for a decoder config (used by synth). parse_hf_config(to_hf_config(c)) == c.
nlohmann::json to_hf_config(const ModelConfig& config);

}  // namespace loopvla
