#include <gtest/gtest.h>

#include "importer/hf_config.h"
#include "pipeline/synth.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

using json = nlohmann::json;

json qwen3_vl_2b_config() {
  return json::parse(R"({
    "architectures": ["Qwen3VLForConditionalGeneration"], "model_type": "qwen3_vl",
    "image_token_id": 151655, "video_token_id": 151656, "vision_start_token_id": 151652,
    "tie_word_embeddings": true,
    "text_config": {"model_type": "qwen3_vl_text", "hidden_size": 2048, "intermediate_size": 6144,
      "num_hidden_layers": 28, "num_attention_heads": 16, "num_key_value_heads": 8, "head_dim": 128,
      "rms_norm_eps": 1e-06, "rope_theta": 5000000, "vocab_size": 151936, "hidden_act": "silu",
      "max_position_embeddings": 262144, "attention_bias": false,
      "rope_scaling": {"rope_type": "default", "mrope_section": [24, 20, 20], "mrope_interleaved": true}},
    "vision_config": {"depth": 24, "hidden_size": 1024, "out_hidden_size": 2048, "patch_size": 16,
      "spatial_merge_size": 2, "num_heads": 16, "intermediate_size": 4096, "num_position_embeddings": 2304,
      "deepstack_visual_indexes": [5, 11, 17], "hidden_act": "gelu_pytorch_tanh"}})");
}

std::string error_of(const json& config) {
  try {
    parse_hf_config(config, "config.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(HfConfig, Qwen3VlReadsTextConfigAndKeepsVision) {
  const ModelConfig m = parse_hf_config(qwen3_vl_2b_config(), "config.json");
  const DecoderConfig& c = m.decoder;
  EXPECT_EQ(c.architecture, Architecture::kQwen3VL);
  EXPECT_EQ(c.hidden_size, 2048);
  EXPECT_EQ(c.num_layers, 28);
  EXPECT_EQ(c.num_kv_heads, 8);
  EXPECT_EQ(c.rope.theta, 5e6);
  EXPECT_EQ(c.rope.mrope_section, (std::vector<int64_t>{24, 20, 20}));
  EXPECT_TRUE(c.rope.mrope_interleaved);
  EXPECT_TRUE(c.tie_word_embeddings);
  EXPECT_TRUE(c.qk_norm);
  ASSERT_TRUE(m.vision.has_value());
  EXPECT_EQ(m.vision->depth, 24);
  EXPECT_EQ(m.vision->raw["num_heads"], 16);
  EXPECT_EQ(m.vision->num_heads, 16);
  EXPECT_EQ(m.vision->intermediate_size, 4096);
  EXPECT_EQ(m.vision->deepstack_visual_indexes, (std::vector<int64_t>{5, 11, 17}));
  EXPECT_EQ(m.vision->patch_values(), 3 * 2 * 16 * 16);
  EXPECT_EQ(m.image_token_id, 151655);
}

TEST(HfConfig, TransformersV5RopeParameters) {
  json c = qwen3_vl_2b_config();
  c["text_config"].erase("rope_scaling");
  c["text_config"].erase("rope_theta");
  c["text_config"]["rope_parameters"] = {{"rope_type", "default"}, {"rope_theta", 1e6}, {"mrope_section", {24, 20, 20}}, {"mrope_interleaved", true}};
  const ModelConfig m = parse_hf_config(c, "config.json");
  EXPECT_EQ(m.decoder.rope.theta, 1e6);
  EXPECT_EQ(m.decoder.rope.mrope_section.size(), 3u);
}

TEST(HfConfig, Llama3RopeScaling) {
  const json c = json::parse(R"({"architectures":["LlamaForCausalLM"],"hidden_size":64,"num_hidden_layers":2,
    "num_attention_heads":4,"intermediate_size":128,"vocab_size":100,
    "rope_scaling":{"rope_type":"llama3","factor":8.0,"low_freq_factor":1.0,"high_freq_factor":4.0,"original_max_position_embeddings":8192}})");
  const ModelConfig m = parse_hf_config(c, "config.json");
  EXPECT_EQ(m.decoder.rope.type, "llama3");
  EXPECT_EQ(m.decoder.rope.factor, 8.0);
  EXPECT_EQ(m.decoder.head_dim, 16);
  EXPECT_EQ(m.decoder.num_kv_heads, 4) << "absent num_key_value_heads means multi-head attention";
}

TEST(HfConfig, BadFieldsAreNamed) {
  const json good = qwen3_vl_2b_config();
  struct Case {
    std::function<void(json&)> edit;
    const char* expected;
  };
  const std::vector<Case> cases = {
      {[](json& c) { c["text_config"].erase("hidden_size"); }, "text_config: field 'hidden_size' is required"},
      {[](json& c) { c["text_config"]["hidden_size"] = -4; }, "field 'hidden_size' = -4 is outside"},
      {[](json& c) { c["text_config"]["hidden_size"] = "big"; }, "field 'hidden_size' must be an integer"},
      {[](json& c) { c["text_config"]["num_key_value_heads"] = 3; }, "'num_key_value_heads' = 3 does not divide"},
      {[](json& c) { c["text_config"]["head_dim"] = 127; }, "must be even"},
      {[](json& c) { c["text_config"]["hidden_act"] = "mish"; }, "'hidden_act' = 'mish' is not a supported activation"},
      {[](json& c) { c["text_config"]["rope_scaling"]["rope_type"] = "yarn"; }, "'rope_type' = 'yarn' is not supported"},
      {[](json& c) { c["text_config"]["rope_scaling"]["mrope_section"] = {24, 20, 21}; }, "sums to 65 but head_dim/2 is 64"},
      {[](json& c) { c["text_config"]["rms_norm_eps"] = 0; }, "'rms_norm_eps' must be a positive finite number"},
      {[](json& c) { c["text_config"]["num_experts"] = 8; }, "mixture-of-experts models are not supported"},
      {[](json& c) { c.erase("text_config"); }, "needs an object 'text_config'"},
      {[](json& c) { c["architectures"] = {"GPT2LMHeadModel"}; }, "unknown architecture 'GPT2LMHeadModel'"},
      {[](json& c) { c["architectures"] = "Qwen3ForCausalLM"; }, "'architectures' must be a list of one name"},
      {[](json& c) { c.erase("architectures"); }, "field 'architectures' is required"},
  };
  for (const Case& k : cases) {
    json c = good;
    k.edit(c);
    EXPECT_NE(error_of(c).find(k.expected), std::string::npos) << "expected \"" << k.expected << "\", got \"" << error_of(c) << "\"";
  }
}

TEST(HfConfig, Qwen2SlidingWindowOnlyWhenEnabled) {
  json c = json::parse(R"({"architectures":["Qwen2ForCausalLM"],"hidden_size":8,"num_hidden_layers":1,
    "num_attention_heads":2,"intermediate_size":8,"vocab_size":10,"sliding_window":4096,"use_sliding_window":false})");
  EXPECT_NO_THROW(parse_hf_config(c, "config.json"));
  c["use_sliding_window"] = true;
  EXPECT_NE(error_of(c).find("'sliding_window' = 4096: sliding-window attention is not supported"), std::string::npos);
}

TEST(HfConfig, PresetsRoundTripThroughConfigJson) {
  for (const char* preset : {"tiny", "small", "qwen3-vl-2b"}) {
    for (const char* arch : {"", "qwen3", "qwen2", "llama", "qwen3-vl"}) {
      const ModelConfig m = synth_preset_config(preset, arch);
      const ModelConfig back = parse_hf_config(to_hf_config(m), "config.json");
      const DecoderConfig &a = m.decoder, &b = back.decoder;
      EXPECT_EQ(a.architecture, b.architecture);
      EXPECT_EQ(a.hidden_size, b.hidden_size);
      EXPECT_EQ(a.num_layers, b.num_layers);
      EXPECT_EQ(a.num_kv_heads, b.num_kv_heads);
      EXPECT_EQ(a.head_dim, b.head_dim);
      EXPECT_EQ(a.rope.theta, b.rope.theta);
      EXPECT_EQ(a.rope.mrope_section, b.rope.mrope_section);
      EXPECT_EQ(a.tie_word_embeddings, b.tie_word_embeddings);
      EXPECT_EQ(a.qkv_bias, b.qkv_bias);
      EXPECT_EQ(a.qk_norm, b.qk_norm);
      EXPECT_EQ(m.vision.has_value(), back.vision.has_value());
    }
  }
}

}  // namespace
}  // namespace loopvla
