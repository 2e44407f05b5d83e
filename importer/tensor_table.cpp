#include "importer/tensor_table.h"

namespace loopvla {
namespace {

using Shape = std::vector<int64_t>;

// When a row applies: every config, or only when a config flag asks for the tensor.
enum class When : uint8_t { kAlways, kQkNorm, kQkvBias, kOBias, kMlpBias, kUntied };

// Where a row sits in the table: before the layer stack, once per layer, or after it.
enum class Place : uint8_t { kBefore, kLayer, kAfter };

struct Row {
  const char* suffix;  // after "model.layers.{L}." for layer rows, the whole name otherwise
  Place place;
  When when;
  TensorGroup group;
  Shape (*shape)(const DecoderConfig&);
};

constexpr Row kRows[] = {
    {"model.embed_tokens.weight", Place::kBefore, When::kAlways, TensorGroup::kEmbedding,
     [](const DecoderConfig& c) { return Shape{c.vocab_size, c.hidden_size}; }},
    {"input_layernorm.weight", Place::kLayer, When::kAlways, TensorGroup::kNorm,
     [](const DecoderConfig& c) { return Shape{c.hidden_size}; }},
    {"self_attn.q_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_heads * c.head_dim, c.hidden_size}; }},
    {"self_attn.q_proj.bias", Place::kLayer, When::kQkvBias, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_heads * c.head_dim}; }},
    {"self_attn.k_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_kv_heads * c.head_dim, c.hidden_size}; }},
    {"self_attn.k_proj.bias", Place::kLayer, When::kQkvBias, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_kv_heads * c.head_dim}; }},
    {"self_attn.v_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_kv_heads * c.head_dim, c.hidden_size}; }},
    {"self_attn.v_proj.bias", Place::kLayer, When::kQkvBias, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.num_kv_heads * c.head_dim}; }},
    {"self_attn.q_norm.weight", Place::kLayer, When::kQkNorm, TensorGroup::kNorm,
     [](const DecoderConfig& c) { return Shape{c.head_dim}; }},
    {"self_attn.k_norm.weight", Place::kLayer, When::kQkNorm, TensorGroup::kNorm,
     [](const DecoderConfig& c) { return Shape{c.head_dim}; }},
    {"self_attn.o_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.hidden_size, c.num_heads * c.head_dim}; }},
    {"self_attn.o_proj.bias", Place::kLayer, When::kOBias, TensorGroup::kAttention,
     [](const DecoderConfig& c) { return Shape{c.hidden_size}; }},
    {"post_attention_layernorm.weight", Place::kLayer, When::kAlways, TensorGroup::kNorm,
     [](const DecoderConfig& c) { return Shape{c.hidden_size}; }},
    {"mlp.gate_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.intermediate_size, c.hidden_size}; }},
    {"mlp.gate_proj.bias", Place::kLayer, When::kMlpBias, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.intermediate_size}; }},
    {"mlp.up_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.intermediate_size, c.hidden_size}; }},
    {"mlp.up_proj.bias", Place::kLayer, When::kMlpBias, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.intermediate_size}; }},
    {"mlp.down_proj.weight", Place::kLayer, When::kAlways, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.hidden_size, c.intermediate_size}; }},
    {"mlp.down_proj.bias", Place::kLayer, When::kMlpBias, TensorGroup::kMlp,
     [](const DecoderConfig& c) { return Shape{c.hidden_size}; }},
    {"model.norm.weight", Place::kAfter, When::kAlways, TensorGroup::kNorm,
     [](const DecoderConfig& c) { return Shape{c.hidden_size}; }},
    {"lm_head.weight", Place::kAfter, When::kUntied, TensorGroup::kLmHead,
     [](const DecoderConfig& c) { return Shape{c.vocab_size, c.hidden_size}; }},
};

bool applies(When when, const DecoderConfig& c) {
  switch (when) {
    case When::kAlways: return true;
    case When::kQkNorm: return c.qk_norm;
    case When::kQkvBias: return c.qkv_bias;
    case When::kOBias: return c.o_bias;
    case When::kMlpBias: return c.mlp_bias;
    case When::kUntied: return true;  // optional when tied; see below
  }
  return false;
}

bool starts_with(const std::string& s, const std::string& prefix) { return s.rfind(prefix, 0) == 0; }

}  // namespace

std::string hf_tensor_name(Architecture arch, const std::string& canonical) {
  if (arch == Architecture::kQwen3VL && starts_with(canonical, "model.")) {
    return "model.language_model." + canonical.substr(6);
  }
  return canonical;
}

std::vector<TensorSpec> decoder_tensor_table(const DecoderConfig& config) {
  std::vector<TensorSpec> specs;
  auto add = [&](const Row& row, const std::string& name, int64_t layer) {
    TensorSpec spec{name, hf_tensor_name(config.architecture, name), row.shape(config), row.group, layer, true};
    if (row.when == When::kUntied) spec.required = !config.tie_word_embeddings;
    specs.push_back(std::move(spec));
  };
  for (const Row& row : kRows) {
    if (row.place == Place::kBefore && applies(row.when, config)) add(row, row.suffix, -1);
  }
  for (int64_t layer = 0; layer < config.num_layers; ++layer) {
    for (const Row& row : kRows) {
      if (row.place == Place::kLayer && applies(row.when, config)) {
        add(row, "model.layers." + std::to_string(layer) + "." + row.suffix, layer);
      }
    }
  }
  for (const Row& row : kRows) {
    if (row.place == Place::kAfter && applies(row.when, config)) add(row, row.suffix, -1);
  }
  return specs;
}

bool is_ignorable_leftover(const std::string& hf_name) {
  const std::string suffix = "rotary_emb.inv_freq";
  return hf_name.size() >= suffix.size() && hf_name.compare(hf_name.size() - suffix.size(), suffix.size(), suffix) == 0;
}

bool is_vision_tensor(Architecture arch, const std::string& hf_name) {
  return arch == Architecture::kQwen3VL && starts_with(hf_name, "model.visual.");
}

}  // namespace loopvla
