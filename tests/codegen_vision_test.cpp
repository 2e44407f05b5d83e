// The vision tower in a generated runtime (tests/codegen/build_projects.sh builds WORK/vision-rt:
// a tiny Qwen3-VL loop model converted for two 16x16 views, taking 20x12 camera frames): camera
// frames through policy.h are bit-identical to the interpreter on the same frames (verify at
// atol 0, 1 and 2 threads), a step allocates nothing, and wrong frames or flags are named errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "runtime/io/safetensors.h"
#include "runtime/io/safetensors_writer.h"
#include "runtime/io/tensor_io.h"
#include "test_util.h"

namespace loopvla {
namespace {

namespace fs = std::filesystem;
using test::read_text;
using test::run_cli;
using test::run_command;

std::string work(const std::string& name) { return std::string(LOOPVLA_CODEGEN_WORK) + "/" + name; }

// The tiny synth's ids: vision_start 252, image pad 253, action 254, sufficiency 255 (policy.h's).
std::vector<int64_t> image_prompt() {
  std::vector<int64_t> ids = {1, 2, 252, 253, 253, 253, 253, 3, 252, 253, 253, 253, 253, 5, 6};
  ids.insert(ids.end(), 8, 254);
  ids.insert(ids.end(), 3, 255);
  return ids;
}

// frames U8 [views, height, width, 3] (a smooth pattern with detail, as a camera sees) and input_ids.
void write_frame_inputs(const std::string& path, int64_t views, int64_t height, int64_t width) {
  std::vector<uint8_t> frames(static_cast<size_t>(views * height * width * 3));
  for (size_t i = 0; i < frames.size(); ++i) frames[i] = static_cast<uint8_t>((i * 37 + i / 60 * 11) % 256);
  const std::vector<int64_t> ids = image_prompt();
  std::vector<TensorToWrite> tensors;
  tensors.push_back(tensor_from_bytes("frames", DType::kU8, {views, height, width, 3}, std::as_bytes(std::span(frames))));
  tensors.push_back(tensor_from_bytes("input_ids", DType::kI64, {static_cast<int64_t>(ids.size())}, std::as_bytes(std::span(ids))));
  write_safetensors(path, std::move(tensors), {});
}

TEST(CodegenVision, PolicyHeaderTakesCameraFrames) {
  const std::string header = read_text(work("vision-rt/policy.h"));
  EXPECT_NE(header.find("const uint8_t* frames;  /* u8[2, 12, 20, 3]"), std::string::npos) << header;
  EXPECT_NE(header.find("#define POLICY_VIEWS 2 "), std::string::npos);
  EXPECT_NE(header.find("#define POLICY_IMAGE_GRIDS {1, 4, 4, 1, 4, 4}"), std::string::npos);
  const std::string model = read_text(work("vision-rt/model.cpp"));
  EXPECT_NE(model.find("k::segment_attention(kFast"), std::string::npos);
  EXPECT_NE(model.find("k::vision_rope_apply("), std::string::npos) << "the rotary angles are folded tables";
  EXPECT_EQ(model.find("vision_pos_embed("), std::string::npos) << "the position grid is a folded constant";
  EXPECT_NE(model.find("w.constants_vision_pos_embed"), std::string::npos);
  EXPECT_TRUE(fs::exists(work("vision-rt/preprocessor_config.json")));
}

TEST(CodegenVision, CameraFramesAreBitIdenticalToTheInterpreter) {
  test::ScratchDir dir;
  const std::string inputs = dir.file("frames.safetensors");
  write_frame_inputs(inputs, 2, 12, 20);
  for (int threads : {1, 2}) {
    for (const char* recipe : {"fixed:2", "optimal"}) {
      const auto r = run_cli("verify " + work("vision-loop.safetensors") + " " + work("vision-rt") + " --inputs " + inputs + " --atol 0 --rtol 0 --threads " +
                             std::to_string(threads) + " --recipe " + recipe);
      EXPECT_EQ(r.exit_code, 0) << threads << " " << recipe << "\n" << r.output;
      EXPECT_NE(r.output.find("PASSED (atol 0, rtol 0"), std::string::npos) << r.output;
    }
  }
  // The comparison covers the tower's own outputs, and they are not trivial.
  const auto p = run_command(work("vision-rt/build/policy") + " --inputs " + inputs + " -o " + dir.file("out.safetensors"));
  ASSERT_EQ(p.exit_code, 0) << p.output;
  const auto out = read_tensor_file(dir.file("out.safetensors"));
  ASSERT_TRUE(out.count("image_embeds"));
  EXPECT_EQ(out.at("image_embeds").shape, (std::vector<int64_t>{8, 64}));
  double energy = 0;
  for (float v : out.at("image_embeds").f32) energy += static_cast<double>(v) * v;
  EXPECT_GT(energy, 1e-3);
  EXPECT_EQ(out.at("deepstack_embeds").shape[1], 8);
}

// --quantize-tower: the tower's linears are int8 too (the file holds their codes, not the floats);
// the generated runtime is bit-identical to the interpreter on them, and against the float model
// the image embeddings and every iteration's actions stay within the int8 budget (cosine >= 0.995).
TEST(CodegenVision, Int8TowerIsBitIdenticalToTheInterpreterAndWithinTheInt8Budget) {
  const SafetensorsFile file(work("vision-int8.safetensors"));
  for (const char* name : {"model.visual.blocks.0.attn.qkv.weight", "model.visual.blocks.0.mlp.linear_fc2.weight", "model.visual.merger.linear_fc1.weight",
                           "model.visual.patch_embed.proj.weight"}) {
    EXPECT_NE(file.find(std::string(name) + ".q8"), nullptr) << name;
    EXPECT_EQ(file.find(name), nullptr) << name;
  }
  test::ScratchDir dir;
  const std::string inputs = dir.file("frames.safetensors"), json = dir.file("report.json");
  write_frame_inputs(inputs, 2, 12, 20);
  const auto same = run_cli("verify " + work("vision-int8.safetensors") + " " + work("vision-int8-rt") + " --inputs " + inputs + " --atol 0 --rtol 0 --recipe optimal");
  EXPECT_EQ(same.exit_code, 0) << same.output;
  const auto budget = run_cli("verify " + work("vision-loop.safetensors") + " " + work("vision-int8.safetensors") + " --inputs " + inputs +
                              " --assets " + work("vision-hf") + " --recipe optimal --json " + json);
  std::ifstream in(json);
  ASSERT_TRUE(in.good()) << budget.output;
  const auto report = nlohmann::json::parse(in);
  int actions = 0;
  double lowest = 1.0, embeds = -1.0;
  for (const auto& c : report.at("iterations")) {
    if (c.at("name").get<std::string>().rfind("actions", 0) != 0) continue;
    EXPECT_GE(c.at("cosine").get<double>(), 0.995) << c.dump();
    lowest = std::min(lowest, c.at("cosine").get<double>());
    ++actions;
  }
  EXPECT_EQ(actions, 4);
  for (const auto& c : report.at("outputs")) {
    if (c.at("name") == "image_embeds") embeds = c.at("cosine").get<double>();
  }
  EXPECT_GE(embeds, 0.995) << report.dump();
  std::printf("int8 tower: image_embeds cosine %.6f, lowest action cosine %.6f\n", embeds, lowest);
}

TEST(CodegenVision, VerifyWithoutAnImageProcessorIsANamedError) {
  test::ScratchDir dir;
  write_frame_inputs(dir.file("frames.safetensors"), 2, 12, 20);
  const auto r = run_cli("verify " + work("vision-loop.safetensors") + " " + work("vision-loop.safetensors") + " --inputs " + dir.file("frames.safetensors"));
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("camera frames"), std::string::npos) << r.output;
}

TEST(CodegenVision, FramesOfTheWrongSizeAreNamedErrors) {
  test::ScratchDir dir;
  write_frame_inputs(dir.file("wrong.safetensors"), 2, 16, 16);
  const auto r = run_command(work("vision-rt/build/policy") + " --inputs " + dir.file("wrong.safetensors") + " -o " + dir.file("out.safetensors"));
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("input 'frames' has shape [2, 16, 16, 3], the runtime takes [2, 12, 20, 3]"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir.file("out.safetensors")));
  write_frame_inputs(dir.file("one.safetensors"), 1, 12, 20);
  const auto one = run_command(work("vision-rt/build/policy") + " --inputs " + dir.file("one.safetensors") + " -o " + dir.file("out.safetensors"));
  EXPECT_EQ(one.exit_code, 2) << one.output;
  EXPECT_NE(one.output.find("the runtime takes [2, 12, 20, 3]"), std::string::npos) << one.output;
}

TEST(CodegenVision, StepWithFramesDoesNotAllocate) {
  for (int threads : {1, 2}) {
    const auto r = run_command(work("alloc_check_vision") + " " + work("vision-rt/weights.bin") + " " + std::to_string(threads) + " 20");
    EXPECT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find("0 heap allocations inside policy_step"), std::string::npos) << r.output;
  }
}

TEST(CodegenVision, FrameFlagsThatDoNotFitTheTowerAreNamedErrors) {
  test::ScratchDir dir;
  const std::string base = "codegen " + work("vision-loop.safetensors") + " -o " + dir.file("rt") + " --assets " + work("vision-hf");
  const auto size = run_cli(base + " --image-size 40x40");
  EXPECT_EQ(size.exit_code, 2);
  EXPECT_NE(size.output.find("--image-size 40x40 is preprocessed to 40x40 (grid 1x10x10) but view 0's tower grid is 1x4x4"), std::string::npos) << size.output;
  const auto views = run_cli(base + " --views 3");
  EXPECT_EQ(views.exit_code, 2);
  EXPECT_NE(views.output.find("--views 3: the model's vision tower was converted for 2 image(s)"), std::string::npos) << views.output;
  // Without --assets the model file's own preprocessor_config.json (convert carried it) is used;
  // a model with none (bundled: synth writes none) and frame flags is a named error.
  const auto own_assets = run_cli("codegen " + work("vision-loop.safetensors") + " -o " + dir.file("own") + " --image-size 16x16");
  EXPECT_EQ(own_assets.exit_code, 0) << own_assets.output;
  const auto no_assets = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("rt") + " --image-size 16x16");
  EXPECT_EQ(no_assets.exit_code, 2);
  EXPECT_NE(no_assets.output.find("need the model's preprocessor_config.json"), std::string::npos) << no_assets.output;
  const auto no_tower = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("rt") + " --assets " + work("vision-hf") + " --image-size 16x16");
  EXPECT_EQ(no_tower.exit_code, 2);
  EXPECT_NE(no_tower.output.find("has no vision tower"), std::string::npos) << no_tower.output;
  EXPECT_FALSE(fs::exists(dir.file("rt")));
  // The default size: the tower's grid (16x16 frames, which smart_resize keeps).
  const auto plain = run_cli(base);
  ASSERT_EQ(plain.exit_code, 0) << plain.output;
  EXPECT_NE(read_text(dir.file("rt/policy.h")).find("u8[2, 16, 16, 3]"), std::string::npos);
}

}  // namespace
}  // namespace loopvla
