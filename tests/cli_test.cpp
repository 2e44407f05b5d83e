// The CLI as a user meets it: exit codes, messages, and no partial output on failure.
#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>

#include "tests/test_util.h"

namespace loopvla {
namespace {

using test::run_cli;

TEST(Cli, InspectJsonOnAFixture) {
  const auto r = run_cli("inspect --json --check-values " + test::data_path("hf-tiny/smollm2"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto report = nlohmann::json::parse(r.output);
  EXPECT_EQ(report["architecture"], "LlamaForCausalLM");
  EXPECT_EQ(report["parameters"]["total"], 1096);
  EXPECT_EQ(report["dtypes"]["BF16"]["tensors"], 20);
}

TEST(Cli, InspectSingleSafetensorsFile) {
  const auto r = run_cli("inspect " + test::data_path("hf-tiny/qwen2/model.safetensors"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("tensors        27"), std::string::npos) << r.output;
}

TEST(Cli, UnsupportedArchitectureExitsTwoWithReason) {
  const auto r = run_cli("inspect " + test::data_path("hf-tiny/qwen3_moe"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("loopvla: error:"), std::string::npos);
  EXPECT_NE(r.output.find("mixture-of-experts"), std::string::npos);
}

TEST(Cli, BadFlagsExitTwo) {
  EXPECT_EQ(run_cli("inspect --no-such-flag x").exit_code, 2);
  EXPECT_EQ(run_cli("frobnicate").exit_code, 2);
  EXPECT_EQ(run_cli("").exit_code, 2);
  const auto r = run_cli("synth --preset tiny --seed notanumber -o /tmp/x");
  EXPECT_EQ(r.exit_code, 2) << r.output;
}

TEST(Cli, MissingPathExitsTwo) {
  const auto r = run_cli("inspect /nonexistent/model");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("/nonexistent/model: no such file or directory"), std::string::npos);
}

TEST(Cli, SynthThenInspect) {
  test::ScratchDir dir;
  const auto w = run_cli("synth --preset tiny --arch qwen2 --dtype f16 --seed 5 -o " + dir.file("m"));
  ASSERT_EQ(w.exit_code, 0) << w.output;
  const auto r = run_cli("inspect --json " + dir.file("m"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(nlohmann::json::parse(r.output)["architecture"], "Qwen2ForCausalLM");
}

TEST(Cli, SynthBadDtypeWritesNothing) {
  test::ScratchDir dir;
  const auto r = run_cli("synth --preset tiny --dtype f8 -o " + dir.file("m"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("--dtype 'f8'"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir.file("m")));
}

TEST(Cli, HelpExitsZero) { EXPECT_EQ(run_cli("--help").exit_code, 0); }

}  // namespace
}  // namespace loopvla
