// Checkpoints that lie: each is a fixture rewritten with one defect, and each must fail with a
// message naming the tensor or field.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include "importer/checkpoint.h"
#include "importer/json_file.h"
#include "runtime/io/safetensors_writer.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {
namespace fs = std::filesystem;

using Edit = std::function<void(std::vector<TensorToWrite>&)>;

// Copies fixture `name` into `dir`, rewriting its single model.safetensors through `edit`.
void copy_with_edit(const std::string& name, const std::string& dir, const Edit& edit) {
  const std::string src = test::data_path("hf-tiny/" + name);
  fs::copy_file(src + "/config.json", dir + "/config.json");
  const SafetensorsFile source(src + "/model.safetensors");
  std::vector<TensorToWrite> tensors;
  for (const auto& t : source.tensors()) tensors.push_back(tensor_from_bytes(t.name, t.dtype, t.shape, source.data(t)));
  edit(tensors);
  write_safetensors(dir + "/model.safetensors", std::move(tensors));
}

void edit_config(const std::string& dir, const std::function<void(nlohmann::json&)>& edit) {
  nlohmann::json config = read_json_file(dir + "/config.json");
  edit(config);
  std::ofstream(dir + "/config.json") << config.dump();
}

std::string open_error(const std::string& dir, bool check_values = false) {
  try {
    const DecoderCheckpoint c = open_hf_checkpoint(dir);
    if (check_values) check_tensor_values(c.store);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TensorToWrite& find(std::vector<TensorToWrite>& tensors, const std::string& name) {
  for (auto& t : tensors) if (t.name == name) return t;
  throw std::logic_error("no " + name);
}

TEST(LyingCheckpoint, MissingTensorIsNamed) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto& ts) {
    std::erase_if(ts, [](const TensorToWrite& t) { return t.name == "model.layers.1.mlp.up_proj.weight"; });
  });
  EXPECT_NE(open_error(dir.path()).find("missing tensor 'model.layers.1.mlp.up_proj.weight' (expected shape [12, 8])"), std::string::npos);
}

TEST(LyingCheckpoint, UnexpectedTensorIsNamed) {
  test::ScratchDir dir;
  static const std::vector<float> extra(4, 0.0f);
  copy_with_edit("qwen2", dir.path(), [](auto& ts) {
    ts.push_back(tensor_from_bytes("model.layers.0.mlp.extra.weight", DType::kF32, {4}, std::as_bytes(std::span(extra))));
  });
  EXPECT_NE(open_error(dir.path()).find("unexpected tensor 'model.layers.0.mlp.extra.weight'"), std::string::npos);
}

TEST(LyingCheckpoint, MisShapedTensorIsNamed) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto& ts) { find(ts, "model.layers.0.self_attn.k_proj.weight").shape = {8, 4}; });
  EXPECT_NE(open_error(dir.path()).find("tensor 'model.layers.0.self_attn.k_proj.weight' has shape [8, 4] but the config implies [4, 8]"),
            std::string::npos);
}

TEST(LyingCheckpoint, IntegerWeightIsRejected) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto& ts) { find(ts, "model.norm.weight").dtype = DType::kI32; });
  EXPECT_NE(open_error(dir.path()).find("'model.norm.weight' has dtype I32; weights must be floating point"), std::string::npos);
}

TEST(LyingCheckpoint, TiedHeadThatDiffersIsRejected) {
  test::ScratchDir dir;
  static std::vector<float> other(13 * 8, 0.25f);
  copy_with_edit("qwen3", dir.path(), [](auto& ts) {
    find(ts, "lm_head.weight") = tensor_from_bytes("lm_head.weight", DType::kF32, {13, 8}, std::as_bytes(std::span(other)));
  });
  EXPECT_NE(open_error(dir.path()).find("differs from the embedding"), std::string::npos);
}

TEST(LyingCheckpoint, UntiedCheckpointWithoutHeadIsRejected) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto& ts) { std::erase_if(ts, [](const TensorToWrite& t) { return t.name == "lm_head.weight"; }); });
  EXPECT_NE(open_error(dir.path()).find("missing tensor 'lm_head.weight'"), std::string::npos);
}

TEST(LyingCheckpoint, ConfigClaimingMoreLayersThanStored) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto&) {});
  edit_config(dir.path(), [](nlohmann::json& c) { c["num_hidden_layers"] = 3; });
  EXPECT_NE(open_error(dir.path()).find("missing tensor 'model.layers.2.input_layernorm.weight'"), std::string::npos);
}

TEST(LyingCheckpoint, ConfigClaimingFewerLayersThanStored) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto&) {});
  edit_config(dir.path(), [](nlohmann::json& c) { c["num_hidden_layers"] = 1; });
  EXPECT_NE(open_error(dir.path()).find("unexpected tensor 'model.layers.1."), std::string::npos);
}

TEST(LyingCheckpoint, NaNWeightFoundByValueCheck) {
  test::ScratchDir dir;
  static std::vector<float> poisoned(12 * 8, 0.5f);
  poisoned[37] = std::numeric_limits<float>::quiet_NaN();
  copy_with_edit("qwen2", dir.path(), [](auto& ts) {
    find(ts, "model.layers.1.mlp.gate_proj.weight") =
        tensor_from_bytes("model.layers.1.mlp.gate_proj.weight", DType::kF32, {12, 8}, std::as_bytes(std::span(poisoned)));
  });
  EXPECT_EQ(open_error(dir.path(), false), "(no error)") << "the scan is opt-in";
  EXPECT_NE(open_error(dir.path(), true).find("tensor 'model.layers.1.mlp.gate_proj.weight' holds a NaN or infinity at element 37"),
            std::string::npos);
}

// Sharded index defects, on a copy of the llama_sharded fixture.
class LyingIndex : public ::testing::Test {
 protected:
  void SetUp() override {
    fs::copy(test::data_path("hf-tiny/llama_sharded"), dir_.path(), fs::copy_options::recursive);
    index_ = read_json_file(dir_.file("model.safetensors.index.json"));
  }
  std::string error_after(const std::function<void(nlohmann::json&)>& edit) {
    edit(index_["weight_map"]);
    std::ofstream(dir_.file("model.safetensors.index.json")) << index_.dump();
    return open_error(dir_.path());
  }
  test::ScratchDir dir_;
  nlohmann::json index_;
};

TEST_F(LyingIndex, TensorMappedToTheWrongShard) {
  EXPECT_NE(error_after([](auto& m) { m["model.norm.weight"] = "model-00001-of-00002.safetensors"; })
                .find("tensor 'model.norm.weight' is mapped to model-00001-of-00002.safetensors in the index"),
            std::string::npos);
}

TEST_F(LyingIndex, ShardTensorMissingFromTheIndex) {
  EXPECT_NE(error_after([](auto& m) { m.erase("model.norm.weight"); }).find("tensor 'model.norm.weight' is not listed in"), std::string::npos);
}

TEST_F(LyingIndex, IndexedTensorAbsentFromItsShard) {
  EXPECT_NE(error_after([](auto& m) { m["model.ghost.weight"] = "model-00002-of-00002.safetensors"; })
                .find("tensor 'model.ghost.weight' is mapped to model-00002-of-00002.safetensors but that shard does not hold it"),
            std::string::npos);
}

TEST_F(LyingIndex, ShardOutsideTheDirectory) {
  EXPECT_NE(error_after([](auto& m) { m["model.norm.weight"] = "../elsewhere.safetensors"; }).find("not a file name in the checkpoint directory"),
            std::string::npos);
}

TEST_F(LyingIndex, MissingShardFile) {
  fs::remove(dir_.file("model-00002-of-00002.safetensors"));
  EXPECT_NE(error_after([](auto&) {}).find("model-00002-of-00002.safetensors: cannot open"), std::string::npos);
}

TEST_F(LyingIndex, TensorInTwoShards) {
  // Rewrite shard 2 to also hold a tensor of shard 1 (listed under shard 1 in the index).
  const std::string shard2 = dir_.file("model-00002-of-00002.safetensors");
  {
    const SafetensorsFile s1(dir_.file("model-00001-of-00002.safetensors"));
    const SafetensorsFile s2(shard2);
    std::vector<TensorToWrite> tensors;
    for (const auto& t : s2.tensors()) tensors.push_back(tensor_from_bytes(t.name, t.dtype, t.shape, s2.data(t)));
    const TensorInfo& dup = *s1.find("model.embed_tokens.weight");
    tensors.push_back(tensor_from_bytes(dup.name, dup.dtype, dup.shape, s1.data(dup)));
    write_safetensors(shard2 + ".new", std::move(tensors));
  }
  fs::rename(shard2 + ".new", shard2);
  EXPECT_NE(error_after([](auto&) {}).find("tensor 'model.embed_tokens.weight' is also in"), std::string::npos);
}

TEST_F(LyingIndex, UnreferencedShardIsNoted) {
  fs::copy_file(dir_.file("model-00002-of-00002.safetensors"), dir_.file("model-00003-of-00002.safetensors"));
  const DecoderCheckpoint c = open_hf_checkpoint(dir_.path());
  bool noted = false;
  for (const auto& n : c.notes) noted |= n.find("model-00003-of-00002.safetensors is not referenced") != std::string::npos;
  EXPECT_TRUE(noted);
}

TEST(LyingCheckpoint, DirectoryWithoutWeights) {
  test::ScratchDir dir;
  fs::copy_file(test::data_path("hf-tiny/qwen2/config.json"), dir.file("config.json"));
  EXPECT_NE(open_error(dir.path()).find("neither model.safetensors nor model.safetensors.index.json"), std::string::npos);
}

TEST(LyingCheckpoint, TruncatedWeightsFile) {
  test::ScratchDir dir;
  copy_with_edit("qwen2", dir.path(), [](auto&) {});
  fs::resize_file(dir.file("model.safetensors"), fs::file_size(dir.file("model.safetensors")) - 3);
  EXPECT_NE(open_error(dir.path()).find("model.safetensors: tensor data ends at byte"), std::string::npos);
}

}  // namespace
}  // namespace loopvla
