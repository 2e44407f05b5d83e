// Generated runtimes (codegen/): golden source, bit-identity with the interpreter through
// `loopvla verify` at atol 0, no heap allocation in step, and refusal of bad weights files and
// bad requests. The projects are built once by the CTest fixture tests/codegen/build_projects.sh
// (into LOOPVLA_CODEGEN_WORK); see there for the two models.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>

#include "runtime/io/tensor_io.h"
#include "runtime/packed_weights.h"
#include "test_util.h"

namespace loopvla {
namespace {

namespace fs = std::filesystem;
using test::run_cli;
using test::run_command;

std::string work(const std::string& name) { return std::string(LOOPVLA_CODEGEN_WORK) + "/" + name; }

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// The generated forward pass and C API of the bundled model, byte for byte. To accept a change:
// LOOPVLA_REGENERATE_GOLDEN=1 ctest -R Codegen.Golden (then review the diff in tests/data/golden).
TEST(Codegen, GoldenSourceForTheBundledModel) {
  test::ScratchDir dir;
  const std::string out = dir.file("rt");
  const auto r = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  for (const char* name : {"model.cpp", "policy.h"}) {
    const std::string golden = test::data_path(std::string("golden/bundled/") + name);
    if (std::getenv("LOOPVLA_REGENERATE_GOLDEN") != nullptr) {
      fs::create_directories(fs::path(golden).parent_path());
      fs::copy_file(out + "/" + name, golden, fs::copy_options::overwrite_existing);
      continue;
    }
    EXPECT_EQ(read_text(out + "/" + name), read_text(golden)) << name << " differs from " << golden
                                                              << "; if intended, regenerate with LOOPVLA_REGENERATE_GOLDEN=1";
  }
}

void expect_bit_identical(const std::string& model, const std::string& runtime, const std::string& recipe, int seq_len, int seed) {
  const auto r = run_cli("verify " + model + " " + runtime + " --random-inputs --seed " + std::to_string(seed) + " --seq-len " + std::to_string(seq_len) +
                         " --recipe " + recipe + " --atol 0 --rtol 0 --save-inputs " + work("inputs-" + model.substr(model.rfind('/') + 1) + "-" + recipe + ".safetensors"));
  EXPECT_EQ(r.exit_code, 0) << recipe << "\n" << r.output;
  EXPECT_NE(r.output.find("PASSED (atol 0, rtol 0"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("selected iteration agrees"), std::string::npos) << r.output;
}

TEST(Codegen, BundledRuntimeIsBitIdenticalToTheInterpreterForEveryRecipe) {
  int seed = 1;
  for (const char* recipe : {"fixed:1", "fixed:2", "fixed:3", "fixed:4", "optimal", "adaptive:0.5", "adaptive:0.68", "adaptive:0.95", "adaptive:1"}) {
    expect_bit_identical(work("bundled-opt.safetensors"), work("bundled-rt"), recipe, 40, seed++);
  }
  // The unoptimized loop model too: fusion and folding are exact on it.
  expect_bit_identical(work("bundled-loop.safetensors"), work("bundled-rt"), "optimal", 40, 99);
}

TEST(Codegen, RealisticProportionsRuntimeIsBitIdenticalToTheInterpreter) {
  int seed = 20;
  for (const char* recipe : {"fixed:3", "optimal", "adaptive:0.68"}) expect_bit_identical(work("small-opt.safetensors"), work("small-rt"), recipe, 200, seed++);
}

// Quantized linears stay quantized in the generated runtime (panel codes and scales, nothing
// decoded at open) and still compute the interpreter's bits: int8 above, int4 groups here.
TEST(Codegen, QuantizedLinearsStayQuantizedAndBitIdentical) {
  int seed = 40;
  for (const char* recipe : {"fixed:2", "optimal", "adaptive:0.68"}) expect_bit_identical(work("bundled-int4-opt.safetensors"), work("bundled-int4-rt"), recipe, 40, seed++);
  for (const char* project : {"small-rt", "bundled-int4-rt"}) {
    const auto bytes = test::read_bytes(work(std::string(project) + "/model.cpp"));
    const std::string source(reinterpret_cast<const char*>(bytes.data()), bytes.size());
    EXPECT_NE(source.find(".decoded_floats = 0,"), std::string::npos) << project << ": quantized weights decoded at open";
    EXPECT_NE(source.find(".quantized = {"), std::string::npos) << project;
  }
}

TEST(Codegen, PlainDecoderRuntimeIsBitIdenticalToTheInterpreter) {
  const auto r = run_cli("verify " + test::data_path("hf-tiny/qwen2") + " " + work("qwen2-rt") + " --random-inputs --seed 3 --seq-len 12 --atol 0 --rtol 0");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ok   logits"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("ok   hidden_states"), std::string::npos) << r.output;
}

TEST(Codegen, StepDoesNotAllocate) {
  const auto r = run_command(work("alloc_check") + " " + work("bundled-rt/weights.bin") + " 254 255");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("18 steps: 0 heap allocations inside policy_step"), std::string::npos) << r.output;
}

TEST(Codegen, PolicyProgramWritesRunsSchemaAndTraces) {
  const std::string inputs = work("inputs.safetensors");
  test::ScratchDir dir;
  const auto policy = run_command(work("bundled-rt/build/policy") + " --inputs " + inputs + " -o " + dir.file("p.safetensors") + " --recipe fixed:3 --trace");
  ASSERT_EQ(policy.exit_code, 0) << policy.output;
  EXPECT_NE(policy.output.find("iteration 1: s "), std::string::npos) << policy.output;
  EXPECT_NE(policy.output.find("iteration 3: s "), std::string::npos) << policy.output;
  EXPECT_NE(policy.output.find("stop"), std::string::npos) << policy.output;
  EXPECT_NE(policy.output.find("selected iteration 3 of 3 run"), std::string::npos) << policy.output;
  const auto run = run_cli("run " + work("bundled-opt.safetensors") + " --inputs " + inputs + " -o " + dir.file("r.safetensors") + " --recipe fixed:3");
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const auto from_policy = read_tensor_file(dir.file("p.safetensors")), from_run = read_tensor_file(dir.file("r.safetensors"));
  ASSERT_EQ(from_policy.size(), from_run.size());
  for (const auto& [name, t] : from_run) {
    ASSERT_TRUE(from_policy.count(name)) << name;
    EXPECT_EQ(from_policy.at(name).shape, t.shape) << name;
    EXPECT_EQ(from_policy.at(name).f32, t.f32) << name;
    EXPECT_EQ(from_policy.at(name).i64, t.i64) << name;
  }
  EXPECT_EQ(from_run.at("actions").shape, (std::vector<int64_t>{3, 8, 7}));
}

// A copy of the bundled weights with `edit` applied, and what the policy program says about it.
test::CommandResult policy_with_weights(const std::function<void(std::vector<uint8_t>&)>& edit) {
  test::ScratchDir dir;
  auto bytes = test::read_bytes(work("bundled-rt/weights.bin"));
  edit(bytes);
  test::write_bytes(dir.file("weights.bin"), bytes);
  return run_command(work("bundled-rt/build/policy") + " --weights " + dir.file("weights.bin") + " --inputs " + work("inputs.safetensors") + " -o " +
                     dir.file("out.safetensors"));
}

TEST(Codegen, PolicyRefusesBadWeightsFiles) {
  const auto flipped = policy_with_weights([](std::vector<uint8_t>& b) { b[b.size() / 2] ^= 0x40; });
  EXPECT_EQ(flipped.exit_code, 2) << flipped.output;
  EXPECT_NE(flipped.output.find("checksum mismatch"), std::string::npos) << flipped.output;
  const auto truncated = policy_with_weights([](std::vector<uint8_t>& b) { b.erase(b.end() - 100, b.end()); });
  EXPECT_EQ(truncated.exit_code, 2);
  EXPECT_NE(truncated.output.find("truncated"), std::string::npos) << truncated.output;
  const auto magic = policy_with_weights([](std::vector<uint8_t>& b) { b[0] = 'X'; });
  EXPECT_NE(magic.output.find("bad magic"), std::string::npos) << magic.output;
  const auto version = policy_with_weights([](std::vector<uint8_t>& b) { b[8] = 9; });
  EXPECT_NE(version.output.find("format version 9"), std::string::npos) << version.output;
  const auto header = policy_with_weights([](std::vector<uint8_t>& b) { b.erase(b.begin() + 10, b.end()); });
  EXPECT_NE(header.output.find("shorter than its 64-byte header"), std::string::npos) << header.output;
  const auto other = run_command(work("bundled-rt/build/policy") + " --weights " + work("small-rt/weights.bin") + " --inputs " +
                                 work("inputs.safetensors") + " -o /dev/null");
  EXPECT_EQ(other.exit_code, 2);
  EXPECT_NE(other.output.find("packed for a different model"), std::string::npos) << other.output;
}

TEST(Codegen, PolicyRefusesBadInputsAndFlags) {
  test::ScratchDir dir;
  const std::string policy = work("bundled-rt/build/policy");
  const auto recipe = run_command(policy + " --inputs " + work("inputs.safetensors") + " -o " + dir.file("o") + " --recipe fixed:9");
  EXPECT_EQ(recipe.exit_code, 2);
  EXPECT_NE(recipe.output.find("k must be within 1..4"), std::string::npos) << recipe.output;
  const auto flag = run_command(policy + " --bogus");
  EXPECT_EQ(flag.exit_code, 2);
  EXPECT_NE(flag.output.find("unknown flag '--bogus'"), std::string::npos) << flag.output;
  // 8 action placeholders are required; a prompt without them is refused, naming the count.
  write_tensor_file(dir.file("short.safetensors"), {{"input_ids", HostTensor::ints({3}, {1, 2, 3})}});
  const auto missing = run_command(policy + " --inputs " + dir.file("short.safetensors") + " -o " + dir.file("o"));
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_NE(missing.output.find("needs exactly 8"), std::string::npos) << missing.output;
  EXPECT_FALSE(fs::exists(dir.file("o")));
}

TEST(Codegen, CodegenRefusesBadRequestsAndLeavesNothingBehind) {
  test::ScratchDir dir;
  fs::create_directories(dir.file("precious"));
  test::write_bytes(dir.file("precious/notes.txt"), {'h', 'i'});
  const auto occupied = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("precious"));
  EXPECT_EQ(occupied.exit_code, 2);
  EXPECT_NE(occupied.output.find("is not a generated project"), std::string::npos) << occupied.output;
  EXPECT_TRUE(fs::exists(dir.file("precious/notes.txt")));
  const auto bound = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("rt") + " --max-seq-len 5000");
  EXPECT_EQ(bound.exit_code, 2);
  EXPECT_NE(bound.output.find("above the graph's bound 1024"), std::string::npos) << bound.output;
  // A bf16 graph is refused until generated runtimes compute bf16 too (the interpreter does).
  ASSERT_EQ(run_cli("optimize " + work("bundled-loop.safetensors") + " -o " + dir.file("bf16.safetensors") + " --precision bf16").exit_code, 0);
  const auto bf16 = run_cli("codegen " + dir.file("bf16.safetensors") + " -o " + dir.file("rt"));
  EXPECT_EQ(bf16.exit_code, 2);
  EXPECT_NE(bf16.output.find("precision is bf16"), std::string::npos) << bf16.output;
  const auto missing = run_cli("codegen " + dir.file("nothing.safetensors") + " -o " + dir.file("rt"));
  EXPECT_EQ(missing.exit_code, 2);
  for (const auto& entry : fs::directory_iterator(dir.path())) EXPECT_EQ(entry.path().filename().string().find("rt"), std::string::npos) << entry.path();
  const auto unbuilt = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("fresh"));
  ASSERT_EQ(unbuilt.exit_code, 0) << unbuilt.output;
  const auto verify = run_cli("verify " + work("bundled-opt.safetensors") + " " + dir.file("fresh") + " --random-inputs");
  EXPECT_EQ(verify.exit_code, 2);
  EXPECT_NE(verify.output.find("has not been built"), std::string::npos) << verify.output;
  // Regenerating over a generated project replaces it.
  const auto again = run_cli("codegen " + work("bundled-opt.safetensors") + " -o " + dir.file("fresh") + " --max-seq-len 64");
  EXPECT_EQ(again.exit_code, 0) << again.output;
  EXPECT_NE(read_text(dir.file("fresh/policy.h")).find("#define POLICY_MAX_SEQ_LEN 64 "), std::string::npos);
}

TEST(PackedWeights, ChecksumIsTheSameInPiecesOrWhole) {
  std::vector<std::byte> data(1000);
  for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<std::byte>(i * 7 + 3);
  const uint64_t whole = packed_weights_checksum(data.data(), data.size());
  for (size_t cut : {0, 1, 31, 32, 33, 500, 999}) {
    PackedChecksum pieces;
    pieces.update(data.data(), cut);
    pieces.update(data.data() + cut, data.size() - cut);
    EXPECT_EQ(pieces.finish(), whole) << cut;
  }
  data[500] ^= std::byte{1};
  EXPECT_NE(packed_weights_checksum(data.data(), data.size()), whole);
  EXPECT_NE(packed_weights_checksum(data.data(), 999), packed_weights_checksum(data.data(), 1000));
}

}  // namespace
}  // namespace loopvla
