// The transformers-written fixtures (tests/data/hf-tiny) parse, map and inspect; the unsupported
// ones fail with their reason. Expected counts are worked out from each config by hand.
#include <gtest/gtest.h>

#include "importer/checkpoint.h"
#include "pipeline/inspect.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

std::string fixture(const std::string& name) { return test::data_path("hf-tiny/" + name); }

TEST(Fixtures, Qwen3MapsWithQkNormAndStoredTiedHead) {
  const DecoderCheckpoint c = open_hf_checkpoint(fixture("qwen3"));
  EXPECT_EQ(c.config.decoder.architecture, Architecture::kQwen3);
  EXPECT_EQ(c.config.decoder.head_dim, 6);  // explicit, while hidden/heads = 4
  EXPECT_TRUE(c.config.decoder.qk_norm);
  EXPECT_TRUE(c.config.decoder.tie_word_embeddings);
  EXPECT_TRUE(c.lm_head_stored);
  EXPECT_EQ(c.weights.count("lm_head.weight"), 0u) << "a tied head is the embedding, not a second weight";
  EXPECT_EQ(c.weights.size(), 24u);  // 25 stored minus the tied lm_head
  EXPECT_EQ(c.weight("model.layers.1.self_attn.q_norm.weight").info->shape, (std::vector<int64_t>{6}));
}

TEST(Fixtures, Qwen2HasQkvBiasesAndUntiedHead) {
  const DecoderCheckpoint c = open_hf_checkpoint(fixture("qwen2"));
  EXPECT_TRUE(c.config.decoder.qkv_bias);
  EXPECT_FALSE(c.config.decoder.o_bias);
  EXPECT_EQ(c.config.decoder.head_dim, 4);  // derived: 8 / 2
  EXPECT_EQ(c.weight("model.layers.0.self_attn.k_proj.bias").info->shape, (std::vector<int64_t>{4}));
  EXPECT_EQ(c.weights.count("lm_head.weight"), 1u);
}

TEST(Fixtures, SmolLM2IsBf16TiedLlama) {
  const DecoderCheckpoint c = open_hf_checkpoint(fixture("smollm2"));
  EXPECT_EQ(c.config.decoder.architecture, Architecture::kLlama);
  EXPECT_EQ(c.config.decoder.rope.theta, 100000.0);
  EXPECT_FALSE(c.lm_head_stored);
  EXPECT_EQ(c.weight("model.embed_tokens.weight").info->dtype, DType::kBF16);
}

TEST(Fixtures, ShardedLlamaIgnoresStaleRopeBuffers) {
  const DecoderCheckpoint c = open_hf_checkpoint(fixture("llama_sharded"));
  EXPECT_EQ(c.store.files().size(), 2u);
  EXPECT_EQ(c.weights.size(), 21u);
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_NE(c.notes[0].find("rotary_emb.inv_freq"), std::string::npos);
}

TEST(Fixtures, InspectCountsParametersByGroup) {
  // qwen3: embed 13x8; per layer q 12x8, k 6x8, v 6x8, o 8x12 = 288; mlp 3 x 96 = 288;
  // norms 8 + 8 + 6 + 6 = 28 per layer, + final 8.
  const auto r = inspect_path(fixture("qwen3"), InspectOptions{true});
  EXPECT_EQ(r["parameters"]["embedding"], 104);
  EXPECT_EQ(r["parameters"]["attention"], 576);
  EXPECT_EQ(r["parameters"]["mlp"], 576);
  EXPECT_EQ(r["parameters"]["norm"], 64);
  EXPECT_EQ(r["parameters"]["lm_head"], 0);
  EXPECT_EQ(r["parameters"]["total"], 1320);
  EXPECT_EQ(r["tying"], "tied (lm_head stored, identical to the embedding)");
  EXPECT_EQ(r["dtypes"]["F32"]["tensors"], 25);
  EXPECT_TRUE(r["values_checked"].get<bool>());
  // qwen2: q 8x8+8, k 4x8+4, v 4x8+4, o 8x8 = 208 per layer.
  const auto q2 = inspect_path(fixture("qwen2"), {});
  EXPECT_EQ(q2["parameters"]["attention"], 416);
  EXPECT_EQ(q2["parameters"]["lm_head"], 96);
  EXPECT_EQ(q2["tying"], "untied");
}

void expect_unsupported(const std::string& name, const std::string& reason) {
  try {
    open_hf_checkpoint(fixture(name));
    FAIL() << name << " must be rejected";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(reason), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("config.json"), std::string::npos) << e.what();
  }
}

TEST(Fixtures, MistralSlidingWindowIsUnsupported) { expect_unsupported("mistral", "sliding-window attention is not supported"); }
TEST(Fixtures, Qwen3MoeIsUnsupported) { expect_unsupported("qwen3_moe", "mixture-of-experts models are not supported"); }

TEST(Fixtures, EveryFixtureValueIsFinite) {
  for (const char* name : {"qwen3", "qwen2", "smollm2", "llama_sharded"}) {
    EXPECT_NO_THROW(check_tensor_values(open_hf_checkpoint(fixture(name)).store)) << name;
  }
}

}  // namespace
}  // namespace loopvla
