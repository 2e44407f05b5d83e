#include "importer/hf_config.h"

#include <cmath>

#include "importer/json_file.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

using json = nlohmann::json;

// Dimension fields are bounded so shape arithmetic downstream cannot overflow.
constexpr int64_t kMaxDimension = int64_t{1} << 24;

struct FieldReader {
  const json& obj;
  std::string label;  // "config.json" or "config.json: text_config"

  [[noreturn]] void fail(const std::string& field, const std::string& what) const {
    throw InputError(label + ": field '" + field + "' " + what);
  }
  bool has(const char* field) const { return obj.contains(field) && !obj[field].is_null(); }

  int64_t dimension(const char* field) const {
    if (!has(field)) fail(field, "is required");
    return dimension_value(field, obj[field]);
  }
  int64_t dimension_or(const char* field, int64_t fallback) const { return has(field) ? dimension(field) : fallback; }
  int64_t dimension_value(const std::string& field, const json& v) const {
    if (!v.is_number_integer()) fail(field, "must be an integer");
    const int64_t value = v.get<int64_t>();
    if (value <= 0 || value > kMaxDimension) fail(field, "= " + std::to_string(value) + " is outside 1.." + std::to_string(kMaxDimension));
    return value;
  }
  double positive_number_or(const char* field, double fallback) const {
    if (!has(field)) return fallback;
    if (!obj[field].is_number()) fail(field, "must be a number");
    const double value = obj[field].get<double>();
    if (!(value > 0.0) || !std::isfinite(value)) fail(field, "must be a positive finite number");
    return value;
  }
  bool flag_or(const char* field, bool fallback) const {
    if (!has(field)) return fallback;
    if (!obj[field].is_boolean()) fail(field, "must be true or false");
    return obj[field].get<bool>();
  }
  std::string string_or(const char* field, const std::string& fallback) const {
    if (!has(field)) return fallback;
    if (!obj[field].is_string()) fail(field, "must be a string");
    return obj[field].get<std::string>();
  }
};

struct UnsupportedArchitecture {
  const char* name;
  const char* reason;
};
constexpr UnsupportedArchitecture kKnownUnsupported[] = {
    {"MistralForCausalLM", "sliding-window attention"},
    {"MixtralForCausalLM", "mixture of experts"},
    {"Qwen3MoeForCausalLM", "mixture of experts"},
    {"Qwen2MoeForCausalLM", "mixture of experts"},
    {"Qwen3VLMoeForConditionalGeneration", "mixture of experts"},
};

std::string architecture_string(const json& config, const std::string& label) {
  if (config.contains("architectures")) {
    const json& list = config["architectures"];
    if (!list.is_array() || list.size() != 1 || !list[0].is_string()) {
      throw InputError(label + ": field 'architectures' must be a list of one name");
    }
    return list[0].get<std::string>();
  }
  throw InputError(label + ": field 'architectures' is required");
}

// MoE and active sliding windows change the computation; refuse rather than compute something else.
void reject_unsupported_features(const FieldReader& f) {
  for (const char* moe_field : {"num_experts", "num_local_experts", "n_routed_experts"}) {
    if (f.has(moe_field) && f.obj[moe_field].is_number_integer() && f.obj[moe_field].get<int64_t>() > 0) {
      f.fail(moe_field, "= " + std::to_string(f.obj[moe_field].get<int64_t>()) + ": mixture-of-experts models are not supported");
    }
  }
  const bool window_flag_present = f.obj.contains("use_sliding_window");
  const bool window_enabled = window_flag_present ? f.flag_or("use_sliding_window", false) : f.has("sliding_window");
  if (window_enabled && f.has("sliding_window")) {
    f.fail("sliding_window", "= " + f.obj["sliding_window"].dump() + ": sliding-window attention is not supported");
  }
  if (window_enabled) f.fail("use_sliding_window", "is true: sliding-window attention is not supported");
}

Activation parse_activation(const FieldReader& f, const char* fallback = "silu") {
  const std::string act = f.string_or("hidden_act", fallback);
  if (act == "silu" || act == "swish") return Activation::kSilu;
  if (act == "gelu") return Activation::kGelu;
  if (act == "gelu_pytorch_tanh") return Activation::kGeluTanh;
  f.fail("hidden_act", "= '" + act + "' is not a supported activation (silu, gelu, gelu_pytorch_tanh)");
}

RopeConfig parse_rope(const FieldReader& f, int64_t head_dim) {
  RopeConfig rope;
  // transformers v5 moves theta and scaling into rope_parameters; older configs use rope_scaling.
  const char* scaling_field = f.has("rope_parameters") ? "rope_parameters" : "rope_scaling";
  rope.theta = f.positive_number_or("rope_theta", 10000.0);
  if (!f.has(scaling_field)) return rope;
  if (!f.obj[scaling_field].is_object()) f.fail(scaling_field, "must be an object");
  const FieldReader s{f.obj[scaling_field], f.label + ": " + scaling_field};
  rope.theta = s.positive_number_or("rope_theta", rope.theta);
  rope.type = s.string_or("rope_type", s.string_or("type", "default"));
  if (rope.type == "mrope") rope.type = "default";  // Qwen2-VL's old spelling: sections, no scaling
  if (rope.type == "linear" || rope.type == "llama3") rope.factor = s.positive_number_or("factor", 1.0);
  if (rope.type == "llama3") {
    rope.low_freq_factor = s.positive_number_or("low_freq_factor", 1.0);
    rope.high_freq_factor = s.positive_number_or("high_freq_factor", 4.0);
    rope.original_max_positions = s.dimension_or("original_max_position_embeddings", 8192);
  }
  if (rope.type != "default" && rope.type != "linear" && rope.type != "llama3") {
    s.fail("rope_type", "= '" + rope.type + "' is not supported (default, linear, llama3)");
  }
  if (s.has("mrope_section")) {
    const json& sections = s.obj["mrope_section"];
    if (!sections.is_array() || sections.size() != 3) s.fail("mrope_section", "must list three section sizes (t, h, w)");
    int64_t total = 0;
    for (const auto& v : sections) {
      rope.mrope_section.push_back(s.dimension_value("mrope_section", v));
      total += rope.mrope_section.back();
    }
    if (total != head_dim / 2) {
      s.fail("mrope_section", "sums to " + std::to_string(total) + " but head_dim/2 is " + std::to_string(head_dim / 2));
    }
    rope.mrope_interleaved = s.flag_or("mrope_interleaved", false);
  }
  return rope;
}

DecoderConfig parse_decoder(const FieldReader& f, Architecture arch) {
  reject_unsupported_features(f);
  DecoderConfig c;
  c.architecture = arch;
  c.model_type = f.string_or("model_type", "");
  c.hidden_size = f.dimension("hidden_size");
  c.num_layers = f.dimension("num_hidden_layers");
  c.num_heads = f.dimension("num_attention_heads");
  c.num_kv_heads = f.dimension_or("num_key_value_heads", c.num_heads);
  if (c.num_heads % c.num_kv_heads != 0) {
    f.fail("num_key_value_heads", "= " + std::to_string(c.num_kv_heads) + " does not divide num_attention_heads = " + std::to_string(c.num_heads));
  }
  if (!f.has("head_dim") && c.hidden_size % c.num_heads != 0) {
    f.fail("head_dim", "is absent and hidden_size is not a multiple of num_attention_heads");
  }
  c.head_dim = f.dimension_or("head_dim", c.hidden_size / c.num_heads);
  if (c.head_dim % 2 != 0) f.fail("head_dim", "= " + std::to_string(c.head_dim) + " must be even for rotary embeddings");
  c.intermediate_size = f.dimension("intermediate_size");
  c.vocab_size = f.dimension("vocab_size");
  c.max_positions = f.dimension_or("max_position_embeddings", 4096);
  c.rms_norm_eps = f.positive_number_or("rms_norm_eps", 1e-6);
  c.rope = parse_rope(f, c.head_dim);
  c.tie_word_embeddings = f.flag_or("tie_word_embeddings", false);
  const bool attention_bias = f.flag_or("attention_bias", false);
  c.qkv_bias = arch == Architecture::kQwen2 || attention_bias;
  c.o_bias = arch != Architecture::kQwen2 && attention_bias;
  c.mlp_bias = arch == Architecture::kLlama && f.flag_or("mlp_bias", false);
  c.qk_norm = arch == Architecture::kQwen3 || arch == Architecture::kQwen3VL;
  c.activation = parse_activation(f);
  if (!c.rope.mrope_section.empty() && arch != Architecture::kQwen3VL) {
    f.fail("rope_scaling", "has mrope_section, which only Qwen3-VL's decoder uses");
  }
  return c;
}

// The tower's shapes, each checked where later code relies on it (heads divide the width, a head
// dim RoPE can split in four, a square position grid, DeepStack layers inside the tower).
VisionConfig parse_vision(const FieldReader& f) {
  VisionConfig v;
  v.depth = f.dimension_or("depth", v.depth);
  v.hidden_size = f.dimension_or("hidden_size", v.hidden_size);
  v.intermediate_size = f.dimension_or("intermediate_size", v.intermediate_size);
  v.num_heads = f.dimension_or("num_heads", v.num_heads);
  v.out_hidden_size = f.dimension_or("out_hidden_size", v.out_hidden_size);
  v.in_channels = f.dimension_or("in_channels", v.in_channels);
  v.patch_size = f.dimension_or("patch_size", v.patch_size);
  v.temporal_patch_size = f.dimension_or("temporal_patch_size", v.temporal_patch_size);
  v.spatial_merge_size = f.dimension_or("spatial_merge_size", v.spatial_merge_size);
  v.num_position_embeddings = f.dimension_or("num_position_embeddings", v.num_position_embeddings);
  v.rope_theta = f.positive_number_or("rope_theta", v.rope_theta);
  v.activation = parse_activation(FieldReader{f.obj, f.label}, "gelu_pytorch_tanh");
  if (v.hidden_size % v.num_heads != 0 || v.head_dim() % 4 != 0) {
    f.fail("num_heads", "= " + std::to_string(v.num_heads) + " must divide hidden_size into heads of a multiple of 4 (2-D RoPE)");
  }
  const auto side = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(v.num_position_embeddings))));
  if (side * side != v.num_position_embeddings) f.fail("num_position_embeddings", "= " + std::to_string(v.num_position_embeddings) + " is not a square grid");
  if (f.has("deepstack_visual_indexes")) {
    const json& list = f.obj["deepstack_visual_indexes"];
    if (!list.is_array()) f.fail("deepstack_visual_indexes", "must be a list of block indexes");
    v.deepstack_visual_indexes.clear();
    for (const json& i : list) {
      if (!i.is_number_integer()) f.fail("deepstack_visual_indexes", "must hold integers");
      v.deepstack_visual_indexes.push_back(i.get<int64_t>());
    }
  }
  for (size_t i = 0; i < v.deepstack_visual_indexes.size(); ++i) {
    const int64_t at = v.deepstack_visual_indexes[i];
    if (at < 0 || at >= v.depth || (i > 0 && at <= v.deepstack_visual_indexes[i - 1])) {
      f.fail("deepstack_visual_indexes", "must be increasing block indexes below depth " + std::to_string(v.depth));
    }
  }
  v.raw = f.obj;
  return v;
}

std::optional<int64_t> optional_token(const json& config, const char* field) {
  if (!config.contains(field) || !config[field].is_number_integer()) return std::nullopt;
  return config[field].get<int64_t>();
}

}  // namespace

std::optional<Architecture> parse_architecture(const std::string& name) {
  for (size_t i = 0; i < static_cast<size_t>(Architecture::kCount); ++i) {
    if (name == kArchitectureNames[i]) return static_cast<Architecture>(i);
  }
  return std::nullopt;
}

const char* activation_name(Activation a) {
  switch (a) {
    case Activation::kSilu: return "silu";
    case Activation::kGelu: return "gelu";
    case Activation::kGeluTanh: return "gelu_pytorch_tanh";
  }
  return "?";
}

ModelConfig parse_hf_config(const json& config, const std::string& label) {
  if (!config.is_object()) throw InputError(label + ": not a JSON object");
  const std::string arch_name = architecture_string(config, label);
  const FieldReader top{config, label};
  const auto arch = parse_architecture(arch_name);
  if (!arch) {
    reject_unsupported_features(top);  // a more specific reason than "unknown architecture" when we have one
    for (const auto& known : kKnownUnsupported) {
      if (arch_name == known.name) throw InputError(label + ": architecture " + arch_name + " is not supported (" + known.reason + ")");
    }
    std::string supported;
    for (const char* n : kArchitectureNames) supported += std::string(supported.empty() ? "" : ", ") + n;
    throw InputError(label + ": unknown architecture '" + arch_name + "' (supported: " + supported + ")");
  }
  ModelConfig model;
  model.raw = config;
  if (*arch == Architecture::kQwen3VL) {
    if (!config.contains("text_config") || !config["text_config"].is_object()) {
      throw InputError(label + ": Qwen3-VL config needs an object 'text_config'");
    }
    json text = config["text_config"];
    // The top level carries tie_word_embeddings for the whole model in released checkpoints.
    if (!text.contains("tie_word_embeddings") && config.contains("tie_word_embeddings")) {
      text["tie_word_embeddings"] = config["tie_word_embeddings"];
    }
    model.decoder = parse_decoder(FieldReader{text, label + ": text_config"}, *arch);
    if (config.contains("vision_config") && config["vision_config"].is_object()) {
      model.vision = parse_vision(FieldReader{config["vision_config"], label + ": vision_config"});
    }
  } else {
    model.decoder = parse_decoder(top, *arch);
  }
  model.image_token_id = optional_token(config, "image_token_id");
  model.video_token_id = optional_token(config, "video_token_id");
  model.vision_start_token_id = optional_token(config, "vision_start_token_id");
  return model;
}

VisionConfig parse_vision_config(const json& vision, const std::string& label) {
  if (!vision.is_object()) throw InputError(label + ": vision_config must be an object");
  return parse_vision(FieldReader{vision, label});
}

ModelConfig read_hf_config(const std::string& path) { return parse_hf_config(read_json_file(path), path); }

json to_hf_config(const ModelConfig& model) {
  const DecoderConfig& c = model.decoder;
  json text = {
      {"model_type", c.model_type},
      {"hidden_size", c.hidden_size},
      {"num_hidden_layers", c.num_layers},
      {"num_attention_heads", c.num_heads},
      {"num_key_value_heads", c.num_kv_heads},
      {"head_dim", c.head_dim},
      {"intermediate_size", c.intermediate_size},
      {"vocab_size", c.vocab_size},
      {"max_position_embeddings", c.max_positions},
      {"rms_norm_eps", c.rms_norm_eps},
      {"rope_theta", c.rope.theta},
      {"tie_word_embeddings", c.tie_word_embeddings},
      {"hidden_act", activation_name(c.activation)},
  };
  if (c.architecture != Architecture::kQwen2) text["attention_bias"] = c.o_bias;
  if (c.architecture == Architecture::kLlama) text["mlp_bias"] = c.mlp_bias;
  if (c.architecture == Architecture::kQwen2 || c.architecture == Architecture::kQwen3) text["use_sliding_window"] = false;
  if (!c.rope.mrope_section.empty() || c.rope.type != "default") {
    json scaling = {{"rope_type", c.rope.type}};
    if (c.rope.type != "default") scaling["factor"] = c.rope.factor;
    if (c.rope.type == "llama3") {
      scaling["low_freq_factor"] = c.rope.low_freq_factor;
      scaling["high_freq_factor"] = c.rope.high_freq_factor;
      scaling["original_max_position_embeddings"] = c.rope.original_max_positions;
    }
    if (!c.rope.mrope_section.empty()) {
      scaling["mrope_section"] = c.rope.mrope_section;
      scaling["mrope_interleaved"] = c.rope.mrope_interleaved;
    }
    text["rope_scaling"] = scaling;
  }
  if (c.architecture != Architecture::kQwen3VL) {
    text["architectures"] = {architecture_name(c.architecture)};
    return text;
  }
  json config = {{"architectures", {architecture_name(c.architecture)}},
                 {"model_type", "qwen3_vl"},
                 {"text_config", text},
                 {"tie_word_embeddings", c.tie_word_embeddings}};
  if (model.vision) config["vision_config"] = model.vision->raw;
  if (model.image_token_id) config["image_token_id"] = *model.image_token_id;
  if (model.video_token_id) config["video_token_id"] = *model.video_token_id;
  if (model.vision_start_token_id) config["vision_start_token_id"] = *model.vision_start_token_id;
  return config;
}

}  // namespace loopvla
