// loopvla verify as a user runs it: identity passes at atol 0, a nudged weight is found at its
// layer, exit codes, reports, plots, replayable inputs.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "runtime/io/safetensors.h"
#include "runtime/io/safetensors_writer.h"
#include "pipeline/synth.h"
#include "runtime/dtype.h"
#include "tests/test_util.h"
#include "verify/compare.h"

namespace loopvla {
namespace {
namespace fs = std::filesystem;

// A copy of checkpoint `src` with one element of `tensor` changed by `delta`.
void write_nudged_copy(const std::string& src, const std::string& dst, const std::string& tensor, float delta) {
  fs::create_directories(dst);
  fs::copy_file(src + "/config.json", dst + "/config.json", fs::copy_options::overwrite_existing);
  const SafetensorsFile file(src + "/model.safetensors");
  std::vector<TensorToWrite> tensors;
  static std::vector<float> nudged;
  for (const auto& t : file.tensors()) {
    if (t.name != tensor) {
      tensors.push_back(tensor_from_bytes(t.name, t.dtype, t.shape, file.data(t)));
      continue;
    }
    nudged.resize(static_cast<size_t>(t.element_count()));
    convert_to_f32(t.dtype, file.data(t).data(), nudged.data(), nudged.size());
    nudged[5] += delta;
    tensors.push_back(tensor_from_bytes(t.name, DType::kF32, t.shape, std::as_bytes(std::span(nudged))));
  }
  write_safetensors(dst + "/model.safetensors", std::move(tensors));
}

class Verify : public ::testing::Test {
 protected:
  void SetUp() override {
    write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kF32, 11}, dir_.file("hf"));
    write_nudged_copy(dir_.file("hf"), dir_.file("nudged"), "model.layers.2.mlp.down_proj.weight", 1e-3f);
  }
  test::ScratchDir dir_;
};

TEST_F(Verify, IdentityConversionPassesAtZeroTolerance) {
  ASSERT_EQ(test::run_cli("convert " + dir_.file("hf") + " -o " + dir_.file("id.safetensors") + " --no-heads --anchor-layers 1 --loop-layers 3 --iterations 1").exit_code, 0);
  const auto r = test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("id.safetensors") + " --random-inputs --seed 4 --seq-len 24 --atol 0 --rtol 0 --mark all --json " + dir_.file("r.json"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("PASSED (atol 0, rtol 0"), std::string::npos);
  const auto report = nlohmann::json::parse(std::ifstream(dir_.file("r.json")));
  EXPECT_TRUE(report["passed"].get<bool>());
  EXPECT_EQ(report["layers"].size(), 4u);
  EXPECT_EQ(report["outputs"][0]["name"], "hidden_states");
  EXPECT_EQ(report["outputs"][0]["max_abs"], 0.0);
  // The fixture, too (HF dir against its identity conversion).
  const std::string fixture = test::data_path("hf-tiny/qwen2");
  ASSERT_EQ(test::run_cli("convert " + fixture + " -o " + dir_.file("q2.safetensors") + " --no-heads --anchor-layers 1 --loop-layers 1 --iterations 1").exit_code, 0);
  EXPECT_EQ(test::run_cli("verify " + fixture + " " + dir_.file("q2.safetensors") + " --random-inputs --seq-len 12 --atol 0 --rtol 0").exit_code, 0);
}

TEST_F(Verify, NudgedWeightIsFoundAtItsLayer) {
  const auto r = test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("nudged") + " --random-inputs --seed 2 --seq-len 16 --mark all --atol 1e-7 --rtol 0 --json " +
                               dir_.file("r.json") + " --plot " + dir_.file("plots"));
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("first divergence: layers.2"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("  ok   layers.1 "), std::string::npos) << r.output;
  const auto report = nlohmann::json::parse(std::ifstream(dir_.file("r.json")));
  EXPECT_EQ(report["first_divergence"], "layers.2");
  EXPECT_FALSE(report["passed"].get<bool>());
  const auto png = test::read_bytes(dir_.file("plots/error_per_layer.png"));
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png[1], 'P');
  EXPECT_EQ(png[2], 'N');
  // A tolerance the perturbation stays within passes.
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("nudged") + " --random-inputs --seed 2 --seq-len 16 --atol 1 --rtol 0").exit_code, 0);
  // --fail-fast stops at the divergence.
  const auto ff = test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("nudged") + " --random-inputs --seed 2 --seq-len 16 --mark all --atol 1e-7 --fail-fast");
  EXPECT_EQ(ff.exit_code, 1);
  EXPECT_EQ(ff.output.find("layers.3 "), std::string::npos) << ff.output;
}

TEST_F(Verify, RandomInputsAreSavedAndReplay) {
  const std::string saved = dir_.file("inputs.safetensors");
  const auto first = test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("nudged") + " --random-inputs --seed 9 --seq-len 8 --save-inputs " + saved + " --atol 1e-7 --rtol 0");
  ASSERT_TRUE(fs::exists(saved)) << first.output;
  const auto replay = test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("nudged") + " --inputs " + saved + " --atol 1e-7 --rtol 0");
  EXPECT_EQ(first.exit_code, replay.exit_code);
  const auto line = [](const std::string& out) { return out.substr(out.find("hidden_states"), 60); };
  EXPECT_EQ(line(first.output), line(replay.output));
}

TEST_F(Verify, LoopModelsComparePerIterationAndDecisions) {
  ASSERT_EQ(test::run_cli("convert " + dir_.file("hf") + " -o " + dir_.file("a.safetensors") + " --anchor-layers 1 --loop-layers 2 --iterations 3").exit_code, 0);
  ASSERT_EQ(test::run_cli("convert " + dir_.file("nudged") + " -o " + dir_.file("b.safetensors") + " --anchor-layers 1 --loop-layers 2 --iterations 3").exit_code, 0);
  const auto same = test::run_cli("verify " + dir_.file("a.safetensors") + " " + dir_.file("a.safetensors") + " --random-inputs --recipe optimal --atol 0 --rtol 0 --plot " + dir_.file("p"));
  EXPECT_EQ(same.exit_code, 0) << same.output;
  EXPECT_NE(same.output.find("actions[iteration 3]"), std::string::npos);
  EXPECT_NE(same.output.find("ok   selected iteration agrees"), std::string::npos);
  EXPECT_TRUE(fs::exists(dir_.file("p/error_per_iteration.png")));
  const auto differ = test::run_cli("verify " + dir_.file("a.safetensors") + " " + dir_.file("b.safetensors") + " --random-inputs --recipe optimal --atol 1e-7 --rtol 0");
  EXPECT_EQ(differ.exit_code, 1) << differ.output;
  EXPECT_NE(differ.output.find("FAIL actions[iteration 1]"), std::string::npos) << differ.output;
}

TEST_F(Verify, UnusableInputsExitTwo) {
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " /nonexistent --random-inputs").exit_code, 2);
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("hf")).exit_code, 2);
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("hf") + " --random-inputs --check-stat median").exit_code, 2);
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " " + dir_.file("hf") + " --random-inputs --atol -1").exit_code, 2);
  EXPECT_EQ(test::run_cli("verify " + dir_.file("hf") + " " + test::data_path("hf-tiny/qwen2") + " --random-inputs --seq-len 8").exit_code, 1)
      << "different models with different shapes: a failed check, not an unusable input";
}

TEST(Compare, StatisticsAndCheckStats) {
  const HostTensor a = HostTensor::floats({4}, {1.0f, 2.0f, 4.0f, 8.0f});
  const HostTensor b = HostTensor::floats({4}, {1.0f, 2.0f, 4.5f, 8.0f});
  Tolerance tol;
  tol.atol = 0.1;
  tol.rtol = 0;
  const Comparison c = compare_tensors("x", a, b, tol);
  EXPECT_DOUBLE_EQ(c.max_abs, 0.5);
  EXPECT_EQ(c.max_abs_index, 2);
  EXPECT_DOUBLE_EQ(c.max_rel, 0.125);
  EXPECT_DOUBLE_EQ(c.mean_abs, 0.125);
  EXPECT_DOUBLE_EQ(c.rms, 0.25);
  EXPECT_DOUBLE_EQ(c.min_atol, 0.5);
  EXPECT_FALSE(c.passed);
  EXPECT_EQ(c.histogram[0], 3);  // three exact matches
  EXPECT_FALSE(compare_tensors("x", a, b, Tolerance::parse_stat(tol, "mean")).passed);  // 0.125 > 0.1
  EXPECT_TRUE(compare_tensors("x", a, b, Tolerance::parse_stat(tol, "quantile:0.5")).passed);  // median |d| = 0
  tol.atol = 0.2;
  EXPECT_TRUE(compare_tensors("x", a, b, Tolerance::parse_stat(tol, "mean")).passed);
  EXPECT_FALSE(compare_tensors("x", a, b, Tolerance::parse_stat(tol, "max")).passed);
  EXPECT_FALSE(compare_tensors("x", a, HostTensor::floats({2, 2}, {1, 2, 4, 8}), tol).passed) << "shapes differ";
}

}  // namespace
}  // namespace loopvla
