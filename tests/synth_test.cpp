#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>

#include "importer/checkpoint.h"
#include "pipeline/synth.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

TEST(Synth, Qwen3Vl2bHasTheRealDecoderShapes) {
  const ModelConfig m = synth_preset_config("qwen3-vl-2b");
  int64_t params = 0;
  for (const TensorSpec& s : decoder_tensor_table(m.decoder)) {
    if (!s.required) continue;
    int64_t n = 1;
    for (int64_t d : s.shape) n *= d;
    params += n;
  }
  // embed 151936*2048; per layer: q,o 2048*2048 each, k,v 1024*2048 each, mlp 3*2048*6144,
  // norms 2*2048 + 2*128; final norm 2048. Tied: no lm_head.
  const int64_t per_layer = 2 * 2048 * 2048 + 2 * 1024 * 2048 + 3 * 2048 * 6144 + 2 * 2048 + 2 * 128;
  EXPECT_EQ(params, 151936LL * 2048 + 28 * per_layer + 2048);
  EXPECT_EQ(m.decoder.rope.mrope_section, (std::vector<int64_t>{24, 20, 20}));
  EXPECT_EQ(m.decoder.rope.theta, 5e6);
}

TEST(Synth, WritesACheckpointThatOpensAndIsDeterministic) {
  test::ScratchDir dir;
  const ModelConfig m = synth_preset_config("tiny", "qwen3-vl");
  write_synthetic_checkpoint(m, {DType::kBF16, 3}, dir.file("a"));
  write_synthetic_checkpoint(m, {DType::kBF16, 3}, dir.file("b"));
  write_synthetic_checkpoint(m, {DType::kBF16, 4}, dir.file("c"));
  const DecoderCheckpoint c = open_hf_checkpoint(dir.file("a"));
  EXPECT_EQ(c.config.decoder.architecture, Architecture::kQwen3VL);
  EXPECT_EQ(c.weight("model.layers.3.self_attn.k_norm.weight").info->dtype, DType::kBF16);
  EXPECT_NO_THROW(check_tensor_values(c.store));
  EXPECT_EQ(test::read_bytes(dir.file("a/model.safetensors")), test::read_bytes(dir.file("b/model.safetensors")));
  EXPECT_NE(test::read_bytes(dir.file("a/model.safetensors")), test::read_bytes(dir.file("c/model.safetensors")));
}

TEST(Synth, EveryArchitectureAndDtypeOpens) {
  test::ScratchDir dir;
  for (const char* arch : {"qwen3", "qwen2", "llama", "qwen3-vl"}) {
    for (DType t : {DType::kF32, DType::kF16, DType::kBF16}) {
      const std::string out = dir.file(std::string(arch) + "-" + std::string(dtype_name(t)));
      write_synthetic_checkpoint(synth_preset_config("tiny", arch), {t, 1}, out);
      const DecoderCheckpoint c = open_hf_checkpoint(out);
      EXPECT_EQ(c.weight("model.norm.weight").info->dtype, t);
    }
  }
}

TEST(Synth, BadPresetAndArchAreErrors) {
  EXPECT_THROW(synth_preset_config("huge"), InputError);
  EXPECT_THROW(synth_preset_config("tiny", "gpt2"), InputError);
  EXPECT_THROW(synth_preset_config("tiny", "", -1), InputError);
}

TEST(Synth, LayersOverridesOnlyTheLayerCount) {
  const ModelConfig full = synth_preset_config("qwen3-vl-2b");
  ModelConfig one = synth_preset_config("qwen3-vl-2b", "", 1);
  EXPECT_EQ(one.decoder.num_layers, 1);
  one.decoder.num_layers = full.decoder.num_layers;
  EXPECT_EQ(to_hf_config(one), to_hf_config(full));
  EXPECT_EQ(synth_preset_config("tiny", "", 0).decoder.num_layers, 4);

  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3", 2), {DType::kBF16, 3}, dir.file("two"));
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 3}, dir.file("four"));
  const DecoderCheckpoint two = open_hf_checkpoint(dir.file("two"));
  const DecoderCheckpoint four = open_hf_checkpoint(dir.file("four"));
  EXPECT_EQ(two.config.decoder.num_layers, 2);
  // Embedding and final norm, then the same tensors per layer (tied: no lm_head).
  ASSERT_EQ((four.weights.size() - 2) % 4, 0u);
  EXPECT_EQ(two.weights.size(), 2 + 2 * (four.weights.size() - 2) / 4);
  // Values depend only on (seed, name): the layers both have are the same bytes.
  for (const char* name : {"model.layers.1.mlp.down_proj.weight", "model.embed_tokens.weight"}) {
    const auto a = two.weight(name).bytes(), b = four.weight(name).bytes();
    EXPECT_TRUE(std::equal(a.begin(), a.end(), b.begin(), b.end())) << name;
  }
  EXPECT_THROW(two.weight("model.layers.2.mlp.down_proj.weight"), InputError);
}

}  // namespace
}  // namespace loopvla
