// The vision tower's kernels and ops checked against values worked out by hand (the PyTorch
// comparison of whole towers is tests/reference/check_vision.py), the tower graph on a synth
// checkpoint (shapes, marks, FLOPs), and the named errors for bad grids and configs.
#include <cmath>
#include <functional>

#include <gtest/gtest.h>

#include "graph/rewrite.h"
#include "importer/decoder_graph.h"
#include "importer/hf_config.h"
#include "importer/vision_graph.h"
#include "interpreter/interpreter.h"
#include "interpreter/model_inputs.h"
#include "passes/flops.h"
#include "passes/passes.h"
#include "graph/verifier.h"
#include "pipeline/synth.h"
#include "runtime/error.h"
#include "runtime/vision_kernels.h"
#include "test_util.h"

namespace loopvla {
namespace {

using kernels::PatchCoord;

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(VisionKernels, PatchesComeInMergeBlockOrder) {
  const std::vector<int64_t> grid = {1, 2, 4};  // one 2x4 image, merge 2: blocks (0,0) then (0,1)
  const auto c = kernels::vision_patch_coords(grid, 2);
  const std::vector<std::pair<int64_t, int64_t>> want = {{0, 0}, {0, 1}, {1, 0}, {1, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}};
  ASSERT_EQ(c.size(), want.size());
  for (size_t i = 0; i < want.size(); ++i) EXPECT_EQ(std::make_pair(c[i].row, c[i].col), want[i]) << i;
  EXPECT_EQ(kernels::vision_frame_lengths(std::vector<int64_t>{2, 2, 4, 1, 4, 2}), (std::vector<int64_t>{8, 8, 8}));
}

// A table of 4x4 cells whose value is 10*row + col in every channel: bilinear interpolation of a
// linear function is exact, so each patch reads 10*y + x at its grid point y, x.
TEST(VisionKernels, PositionGridIsSampledBilinearlyWithAlignedCorners) {
  const int64_t side = 4, dim = 2;
  std::vector<float> table(side * side * dim);
  for (int64_t r = 0; r < side; ++r)
    for (int64_t c = 0; c < side; ++c)
      for (int64_t d = 0; d < dim; ++d) table[(r * side + c) * dim + d] = static_cast<float>(10 * r + c);
  const std::vector<int64_t> grid = {1, 2, 6};  // rows at 0 and 3; columns at 0, 0.6, ..., 3
  std::vector<float> out(12 * dim);
  kernels::vision_pos_embed(table.data(), side, dim, grid, 2, out.data());
  const auto coords = kernels::vision_patch_coords(grid, 2);
  for (size_t p = 0; p < coords.size(); ++p) {
    const double want = 10.0 * 3.0 * static_cast<double>(coords[p].row) + 3.0 * static_cast<double>(coords[p].col) / 5.0;
    EXPECT_NEAR(out[p * dim], want, 1e-5) << "patch " << p;
    EXPECT_EQ(out[p * dim], out[p * dim + 1]);
  }
}

TEST(VisionKernels, RopeTurnsRowPairsByRowAndColumnPairsByColumn) {
  const int64_t hd = 8;  // pairs 0, 1 turn with the row, pairs 2, 3 with the column; f = 100^-i
  const std::vector<int64_t> grid = {1, 2, 2};
  std::vector<float> x(4 * hd, 0.0f), y(4 * hd);
  for (int64_t p = 0; p < 4; ++p)
    for (int64_t i = 0; i < hd / 2; ++i) x[p * hd + i] = 1.0f;  // first halves 1, second halves 0
  std::vector<float> cos(4 * hd / 2), sin(cos.size());
  kernels::vision_rope_tables(hd, grid, 2, 10000.0, cos.data(), sin.data());
  kernels::vision_rope_apply(x.data(), 4, 1, hd, cos.data(), sin.data(), y.data());
  const auto coords = kernels::vision_patch_coords(grid, 2);
  for (size_t p = 0; p < 4; ++p) {
    for (int64_t i = 0; i < hd / 2; ++i) {
      const double pos = static_cast<double>(i < 2 ? coords[p].row : coords[p].col);
      const double angle = pos * std::pow(100.0, -static_cast<double>(i % 2));
      EXPECT_NEAR(y[p * hd + i], std::cos(angle), 1e-6) << p << " " << i;
      EXPECT_NEAR(y[p * hd + i + hd / 2], std::sin(angle), 1e-6) << p << " " << i;
    }
  }
}

// Each frame attends only to itself: a one-row segment returns its own v row, whatever q and k.
TEST(VisionKernels, SegmentAttentionStaysInsideEachSegment) {
  const int64_t dim = 2;
  const std::vector<float> q = {1, 0, 0, 1, 5, 5}, k = {0, 1, 1, 0, 2, 2}, v = {1, 2, 3, 4, 7, 9};
  std::vector<float> out(6);
  ThreadPool pool(1);
  std::vector<float> scratch(static_cast<size_t>(kernels::attention_context_scratch_floats(2, dim, pool.size())));  // the longest segment's
  kernels::segment_attention(kernels::Mode::kFast, q.data(), k.data(), v.data(), 1, dim, 1.0f, std::vector<int64_t>{2, 1}, out.data(),
                             {&pool, scratch.data(), static_cast<int64_t>(scratch.size())});
  EXPECT_FLOAT_EQ(out[4], 7.0f);
  EXPECT_FLOAT_EQ(out[5], 9.0f);
  // Rows 0-1: softmax over the two keys of the first segment only.
  const double e = std::exp(1.0), w0 = 1.0 / (1.0 + e), w1 = e / (1.0 + e);  // query 0 scores k0: 0, k1: 1
  EXPECT_NEAR(out[0], w0 * 1 + w1 * 3, 1e-6);
  EXPECT_NEAR(out[1], w0 * 2 + w1 * 4, 1e-6);
}

class TinyTower : public ::testing::Test {
 protected:
  void SetUp() override {
    write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3-vl"), {DType::kF32, 5}, dir_.path());
    checkpoint_ = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(dir_.path()));
  }
  test::ScratchDir dir_;
  std::shared_ptr<DecoderCheckpoint> checkpoint_;
};

TEST_F(TinyTower, GraphHasTheTowerOutputsAndDeepStackInsideTheAnchorLayers) {
  const std::vector<ImageGrid> grids = {{1, 4, 6}, {1, 8, 4}};
  const Graph g = build_decoder_graph(checkpoint_, {0, true, grids});
  const VisionConfig& v = *checkpoint_->config.vision;
  std::map<std::string, Type> outputs;
  for (const auto& [name, id] : g.outputs()) outputs[name] = g.node(id).type;
  const int64_t tokens = (24 + 32) / 4, hidden = checkpoint_->config.decoder.hidden_size;
  EXPECT_EQ(outputs.at("image_embeds"), (Type{DType::kF32, {tokens, hidden}}));
  EXPECT_EQ(outputs.at("deepstack_embeds"), (Type{DType::kF32, {static_cast<int64_t>(v.deepstack_visual_indexes.size()), tokens, hidden}}));
  int deepstack_adds = 0;
  for_each_node(g, [&](ValueId id) {
    if (g.node(id).name.find(".deepstack.add") != std::string::npos) ++deepstack_adds;
  });
  EXPECT_EQ(deepstack_adds, static_cast<int>(v.deepstack_visual_indexes.size()));

  // Segment attention FLOPs: 4 * L^2 * heads * head_dim per frame, per block.
  double attention = 0;
  for_each_node(g, [&](ValueId id) {
    if (g.node(id).kind == OpKind::kSegmentAttention) attention += 1;
  });
  EXPECT_EQ(attention, static_cast<double>(v.depth));
  EXPECT_GT(count_flops(g, 64).vision, 4.0 * (24 * 24 + 32 * 32) * static_cast<double>(v.hidden_size) * static_cast<double>(v.depth));
}

TEST_F(TinyTower, RunMarksEveryBlockAndChecksTheImageInputs) {
  const std::vector<ImageGrid> grids = {{1, 4, 6}};
  const Graph g = build_decoder_graph(checkpoint_, {0, true, grids});
  const int64_t image = *checkpoint_->config.image_token_id;
  std::vector<int64_t> ids = {1, 2, 3};
  ids.insert(ids.end(), 6, image);
  ids.push_back(4);
  std::map<std::string, HostTensor> inputs = {
      {"input_ids", HostTensor::ints({10}, ids)},
      {"pixel_values", HostTensor::floats({24, checkpoint_->config.vision->patch_values()}, std::vector<float>(24 * 96, 0.25f))}};
  complete_inputs(g, inputs);
  EXPECT_EQ(inputs.at("image_grid_thw").i64, (std::vector<int64_t>{1, 4, 6})) << "taken from the tower's grids";
  RunOptions options;
  options.mark_all = true;
  const auto out = Interpreter(g, 1).run(inputs, options);
  for (int64_t b = 0; b < checkpoint_->config.vision->depth; ++b) EXPECT_TRUE(out.count("vision.blocks." + std::to_string(b))) << b;
  EXPECT_TRUE(out.count("vision.merger"));

  auto wrong_grid = inputs;
  wrong_grid["image_grid_thw"] = HostTensor::ints({1, 3}, {1, 6, 4});
  EXPECT_NE(error_of([&] { complete_inputs(g, wrong_grid); }).find("disagrees with the grids"), std::string::npos);
  auto short_pixels = inputs;
  short_pixels["pixel_values"] = HostTensor::floats({20, 96}, std::vector<float>(20 * 96));
  EXPECT_NE(error_of([&] { complete_inputs(g, short_pixels); }).find("pixel_values has 20 rows"), std::string::npos);
}

// Codegen folds the position grid and the rotary angles into constants: the folded graph verifies
// and computes the same bits as the unfolded one (both forms run in the interpreter).
TEST_F(TinyTower, FoldedVisionConstantsAreBitIdentical) {
  const std::vector<ImageGrid> grids = {{1, 4, 6}, {1, 8, 4}};
  Graph g = build_decoder_graph(checkpoint_, {0, true, grids});
  const int64_t image = *checkpoint_->config.image_token_id;
  std::vector<int64_t> ids = {1, 2};
  ids.insert(ids.end(), 6, image);
  ids.push_back(3);
  ids.insert(ids.end(), 8, image);
  const int64_t values = checkpoint_->config.vision->patch_values();
  std::vector<float> pixels(static_cast<size_t>(56 * values));
  for (size_t i = 0; i < pixels.size(); ++i) pixels[i] = std::sin(0.37f * static_cast<float>(i));
  std::map<std::string, HostTensor> inputs = {{"input_ids", HostTensor::ints({static_cast<int64_t>(ids.size())}, ids)},
                                              {"pixel_values", HostTensor::floats({56, values}, pixels)}};
  complete_inputs(g, inputs);
  const auto before = Interpreter(g, 2).run(inputs, {});
  fold_vision_constants(g);
  verify_graph(g);
  int folded_ropes = 0, pos_embeds = 0;
  for_each_node(g, [&](ValueId id) {
    folded_ropes += g.node(id).kind == OpKind::kVisionRope && g.node(id).operands.size() == 3;
    pos_embeds += g.node(id).kind == OpKind::kVisionPosEmbed;
  });
  EXPECT_EQ(folded_ropes, 2 * checkpoint_->config.vision->depth);
  EXPECT_EQ(pos_embeds, 0);
  const auto after = Interpreter(g, 2).run(inputs, {});
  for (const char* name : {"image_embeds", "deepstack_embeds", "logits"}) {
    ASSERT_TRUE(after.count(name)) << name;
    EXPECT_TRUE(test::same_bits(before.at(name).f32, after.at(name).f32)) << name;
  }
}

TEST_F(TinyTower, GridsThatDoNotMergeAreNamedErrors) {
  const std::vector<ImageGrid> odd = {{1, 4, 5}};
  EXPECT_NE(error_of([&] { build_decoder_graph(checkpoint_, {0, true, odd}); }).find("multiples of the spatial merge size 2"), std::string::npos);
}

TEST(VisionConfig, BadTowerShapesAreNamedErrors) {
  const auto error = [](nlohmann::json v) { return error_of([&] { parse_vision_config(v, "vision_config"); }); };
  const nlohmann::json base = {{"depth", 4}, {"hidden_size", 64}, {"num_heads", 4}, {"num_position_embeddings", 64}, {"deepstack_visual_indexes", {1, 3}}};
  EXPECT_EQ(error(base), "");
  auto heads = base;
  heads["num_heads"] = 8;  // head_dim 8: fine; 6 heads do not divide 64
  EXPECT_EQ(error(heads), "");
  heads["num_heads"] = 6;
  EXPECT_NE(error(heads).find("'num_heads'"), std::string::npos);
  auto grid = base;
  grid["num_position_embeddings"] = 60;
  EXPECT_NE(error(grid).find("not a square grid"), std::string::npos);
  auto deep = base;
  deep["deepstack_visual_indexes"] = {1, 4};
  EXPECT_NE(error(deep).find("below depth 4"), std::string::npos);
}

}  // namespace
}  // namespace loopvla
