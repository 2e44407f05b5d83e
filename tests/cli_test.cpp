// The CLI as a user meets it: exit codes, messages, and no partial output on failure.
#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>

#include "runtime/io/tensor_io.h"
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

// A loop-form file whose loopvla.config is not JSON is named as such; one that lacks what a model
// file needs is a named error too, never an internal one.
TEST(Cli, MalformedModelConfigIsANamedError) {
  const test::ScratchDir dir;
  const auto write = [&](const std::string& name, const std::string& config) {
    const std::string header = R"({"__metadata__":{"loopvla.config":")" + config + R"("},"t":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})";
    test::write_bytes(dir.file(name), test::safetensors_image(header, 4));
    return dir.file(name);
  };
  for (const auto& [config, want] : {std::pair{std::string("{oops"), std::string("loopvla.config: not valid JSON")},
                                     std::pair{std::string("{}"), std::string("")}}) {
    const std::string file = write("bad.safetensors", config);
    const auto r = run_cli("inspect " + file);
    EXPECT_EQ(r.exit_code, 2) << config << ": " << r.output;
    EXPECT_NE(r.output.find(file + ": " + want), std::string::npos) << config << ": " << r.output;
    EXPECT_EQ(r.output.find("internal error"), std::string::npos) << r.output;
  }
}

TEST(Cli, AbsurdThreadCountIsANamedError) {
  const auto r = run_cli("run " + test::data_path("hf-tiny/qwen3") + " --tokens 1,2,3 -o /tmp/loopvla-never-written.safetensors --threads 5000");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("--threads 5000 is above 1024"), std::string::npos) << r.output;
  EXPECT_FALSE(std::filesystem::exists("/tmp/loopvla-never-written.safetensors"));
}

TEST(Cli, HelpExitsZero) { EXPECT_EQ(run_cli("--help").exit_code, 0); }

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

TEST(CliRun, MarkAllWritesEveryLayerOutput) {
  test::ScratchDir dir;
  const auto r = test::run_cli("run " + test::data_path("hf-tiny/qwen2") + " --tokens 1,2,3 --mark all --outputs logits -o " + dir.file("o.safetensors"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto out = read_tensor_file(dir.file("o.safetensors"));
  EXPECT_EQ(out.size(), 3u);  // logits, layers.0, layers.1
  EXPECT_EQ(out.at("layers.1").shape, (std::vector<int64_t>{3, 8}));
  EXPECT_EQ(out.count("hidden_states"), 0u);
}

TEST(CliRun, BadInputsExitTwoWithoutOutput) {
  test::ScratchDir dir;
  const std::string model = test::data_path("hf-tiny/qwen2");
  const std::string out = dir.file("o.safetensors");
  struct Case {
    std::string args, expected;
  };
  for (const Case& c : std::vector<Case>{
           {"--tokens 1,2,x", "'x' is not an integer"},
           {"--tokens 1,500", "outside the vocabulary of 12"},
           {"--tokens 1 --outputs nope", "no output 'nope'"},
           {"--tokens 1 --kernels gpu", "--kernels must be fast or reference"},
           {"--tokens 1 --mark some", "--mark accepts only 'all'"},
           {"", "exactly one of --inputs, --tokens and --instruction"},
           {"--inputs /nonexistent.safetensors", "/nonexistent.safetensors: cannot open"},
       }) {
    const auto r = test::run_cli("run " + model + " " + c.args + " -o " + out);
    EXPECT_EQ(r.exit_code, 2) << c.args;
    EXPECT_NE(r.output.find(c.expected), std::string::npos) << c.args << ": " << r.output;
    EXPECT_FALSE(std::filesystem::exists(out)) << c.args;
  }
}

TEST(CliPrint, PassesPrintAfterAndTimes) {
  const auto r = test::run_cli("print " + test::data_path("hf-tiny/qwen3") + " --passes dce --print-after dce --time-passes");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("// ----- after dce -----"), std::string::npos);
  EXPECT_NE(r.output.find("// pass dce: "), std::string::npos);
  EXPECT_NE(r.output.find("rope(%"), std::string::npos);
  EXPECT_NE(r.output.find("weight @model.layers.1.self_attn.q_norm.weight : f32[6]"), std::string::npos);
  EXPECT_EQ(test::run_cli("print " + test::data_path("hf-tiny/qwen3") + " --passes fold_everything").exit_code, 2);
}

// The pipelines are named pass lists: `print --passes convert` runs what `convert` runs, and
// `--passes optimize` what `optimize` runs.
TEST(CliPrint, NamedPipelinesRunWhatTheCommandsRun) {
  const test::ScratchDir dir;
  const std::string tiny = test::data_path("hf-tiny/qwen3"), loop = dir.file("loop.safetensors");
  const std::string flags = " --anchor-layers 1 --loop-layers 1 --iterations 2";
  ASSERT_EQ(run_cli("convert " + tiny + " -o " + loop + flags).exit_code, 0);
  const auto printed = run_cli("print " + tiny + " --passes convert" + flags);
  ASSERT_EQ(printed.exit_code, 0) << printed.output;
  EXPECT_EQ(printed.output, run_cli("print " + loop).output);
  EXPECT_NE(printed.output.find("loop("), std::string::npos);

  // The tiny model's bound (16 positions) is below 256: the memory plan follows the graph's bound.
  const std::string optimized = dir.file("opt.safetensors");
  const auto optimize = run_cli("optimize " + loop + " -o " + optimized);
  ASSERT_EQ(optimize.exit_code, 0) << optimize.output;
  const auto replanned = run_cli("print " + loop + " --passes optimize");
  ASSERT_EQ(replanned.exit_code, 0) << replanned.output;
  EXPECT_EQ(replanned.output, run_cli("print " + optimized).output);
  EXPECT_NE(replanned.output.find("gate_up_swiglu("), std::string::npos);

  // Conversion passes need the spec, which only an HF directory with the convert flags gives.
  const auto refused = run_cli("print " + loop + " --passes truncate");
  EXPECT_EQ(refused.exit_code, 2);
  EXPECT_NE(refused.output.find("pass 'truncate' needs a loop spec"), std::string::npos) << refused.output;
}

}  // namespace
}  // namespace loopvla
