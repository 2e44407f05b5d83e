// Generated runtimes (codegen/): golden source, bit-identity with the interpreter through
// `loopvla verify` at atol 0 (f32, int8, int4, bf16; 1, 2 and 3 threads), no heap allocation and
// no thread started in step, and refusal of bad weights files and bad requests. The projects are built once by the CTest fixture tests/codegen/build_projects.sh
// (into LOOPVLA_CODEGEN_WORK); see there for the two models.
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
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
using test::read_text;
using test::run_cli;
using test::run_command;

std::string work(const std::string& name) { return std::string(LOOPVLA_CODEGEN_WORK) + "/" + name; }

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

// `loopvla verify MODEL RUNTIME` at atol 0; threads > 0: both sides on that many threads.
void expect_bit_identical(const std::string& model, const std::string& runtime, const std::string& recipe, int seq_len, int seed, int threads = 0) {
  const std::string suffix = threads > 0 ? "-t" + std::to_string(threads) : "";
  const auto r = run_cli("verify " + model + " " + runtime + " --random-inputs --seed " + std::to_string(seed) + " --seq-len " + std::to_string(seq_len) +
                         " --recipe " + recipe + " --atol 0 --rtol 0" + (threads > 0 ? " --threads " + std::to_string(threads) : "") + " --save-inputs " +
                         work("inputs-" + model.substr(model.rfind('/') + 1) + "-" + recipe + suffix + ".safetensors"));
  EXPECT_EQ(r.exit_code, 0) << recipe << " threads " << threads << "\n" << r.output;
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

// The tensors of two safetensors files, element for element (f32 compared as bits).
void expect_same_tensors(const std::string& a, const std::string& b) {
  const auto x = read_tensor_file(a), y = read_tensor_file(b);
  ASSERT_EQ(x.size(), y.size()) << a << " vs " << b;
  for (const auto& [name, t] : x) {
    ASSERT_TRUE(y.count(name)) << name;
    const HostTensor& u = y.at(name);
    EXPECT_EQ(u.shape, t.shape) << name;
    EXPECT_EQ(u.i64, t.i64) << name;
    ASSERT_EQ(u.f32.size(), t.f32.size()) << name;
    EXPECT_TRUE(t.f32.empty() || std::memcmp(u.f32.data(), t.f32.data(), t.f32.size() * sizeof(float)) == 0) << name << ": " << a << " vs " << b;
  }
}

// The policy program on 1, 2 and 3 threads: the same bits as each other, and each as the
// interpreter on as many threads. The small model's shapes are above the kernels' threading
// thresholds, so the work really is split (f32 and int8 panels here, bf16 below).
void expect_thread_count_independent(const std::string& model, const std::string& runtime, const std::vector<int>& counts, int seed) {
  int s = seed;
  for (const int threads : counts) expect_bit_identical(work(model), work(runtime), "optimal", 200, s++, threads);
  const std::string inputs = work("inputs-" + model + "-optimal-t" + std::to_string(counts.front()) + ".safetensors");
  test::ScratchDir dir;
  for (const int threads : counts) {
    const auto r = run_command(work(runtime + "/build/policy") + " --inputs " + inputs + " -o " + dir.file("t" + std::to_string(threads)) + " --recipe optimal --threads " +
                               std::to_string(threads));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_NE(r.output.find(", " + std::to_string(threads) + " threads)"), std::string::npos) << r.output;
    if (threads != counts.front()) expect_same_tensors(dir.file("t" + std::to_string(counts.front())), dir.file("t" + std::to_string(threads)));
  }
}

TEST(Codegen, OutputsDoNotDependOnTheThreadCountF32) { expect_thread_count_independent("small-f32-opt.safetensors", "small-f32-rt", {1, 2, 3}, 60); }

TEST(Codegen, OutputsDoNotDependOnTheThreadCountInt8) { expect_thread_count_independent("small-opt.safetensors", "small-rt", {1, 2, 3}, 70); }

// Precision bf16: the BF16 linear weights are in weights.bin as bf16 panels of their own bits (not
// f32), the code multiplies them with the bf16 GEMM, and the bits are the interpreter's.
TEST(Codegen, Bf16RuntimeIsBitIdenticalToTheInterpreter) {
  expect_thread_count_independent("small-bf16-opt.safetensors", "small-bf16-rt", {1, 2}, 80);
  int seed = 90;
  for (const char* recipe : {"fixed:2", "adaptive:0.68"}) expect_bit_identical(work("small-bf16-opt.safetensors"), work("small-bf16-rt"), recipe, 150, seed++);
  const std::string source = read_text(work("small-bf16-rt/model.cpp"));
  EXPECT_NE(source.find(".bf16 = bf16_at(payload, "), std::string::npos);
  EXPECT_NE(source.find("bf16 panels for k::linear"), std::string::npos);
  EXPECT_EQ(read_text(work("small-f32-rt/model.cpp")).find(".bf16 = "), std::string::npos);
  // The decoder layers' linears hold 2 bytes a weight instead of 4: most of the file.
  const auto bf16_bytes = fs::file_size(work("small-bf16-rt/weights.bin")), f32_bytes = fs::file_size(work("small-f32-rt/weights.bin"));
  EXPECT_LT(static_cast<double>(bf16_bytes), 0.75 * static_cast<double>(f32_bytes)) << bf16_bytes << " vs " << f32_bytes;
}

TEST(Codegen, PlainDecoderRuntimeIsBitIdenticalToTheInterpreter) {
  const auto r = run_cli("verify " + test::data_path("hf-tiny/qwen2") + " " + work("qwen2-rt") + " --random-inputs --seed 3 --seq-len 12 --atol 0 --rtol 0");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ok   logits"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("ok   hidden_states"), std::string::npos) << r.output;
}

TEST(Codegen, StepDoesNotAllocateNorStartThreads) {
  const auto r = run_command(work("alloc_check") + " " + work("bundled-rt/weights.bin"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("18 steps: 0 heap allocations inside policy_step"), std::string::npos) << r.output;
  // Threaded kernels (the small model at S = 200), on pools of 2 and 3.
  for (const int threads : {2, 3}) {
    const auto t = run_command(work("alloc_check_small") + " " + work("small-rt/weights.bin") + " " + std::to_string(threads) + " 189");
    EXPECT_EQ(t.exit_code, 0) << t.output;
    EXPECT_NE(t.output.find("18 steps: 0 heap allocations inside policy_step"), std::string::npos) << t.output;
    const std::string n = std::to_string(threads);
    EXPECT_NE(t.output.find("pool of " + n + " threads; process threads after open " + n + ", after the steps " + n), std::string::npos) << t.output;
  }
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
// `flags` after the weights; with `inputs`, also the step's inputs and an output in the scratch folder.
test::CommandResult policy_with_weights(const std::function<void(std::vector<uint8_t>&)>& edit, const std::string& flags = "", bool inputs = true,
                                        bool* wrote_output = nullptr) {
  test::ScratchDir dir;
  auto bytes = test::read_bytes(work("bundled-rt/weights.bin"));
  edit(bytes);
  test::write_bytes(dir.file("weights.bin"), bytes);
  const std::string step = inputs ? " --inputs " + work("inputs.safetensors") + " -o " + dir.file("out.safetensors") : "";
  test::CommandResult result = run_command(work("bundled-rt/build/policy") + " --weights " + dir.file("weights.bin") + flags + step);
  if (wrote_output != nullptr) *wrote_output = std::filesystem::exists(dir.file("out.safetensors"));
  return result;
}

// Open checks the header only (open stays fast at any size); a payload byte flipped is found by
// --check-weights (policy_verify_weights), with or without a step, and then nothing is written.
TEST(Codegen, PolicyRefusesBadWeightsFiles) {
  const auto flip = [](std::vector<uint8_t>& b) { b[b.size() / 2] ^= 0x40; };
  bool wrote = true;
  const auto flipped = policy_with_weights(flip, " --check-weights", true, &wrote);
  EXPECT_EQ(flipped.exit_code, 2) << flipped.output;
  EXPECT_NE(flipped.output.find("checksum mismatch"), std::string::npos) << flipped.output;
  EXPECT_NE(flipped.output.find("the file is corrupt"), std::string::npos) << flipped.output;
  EXPECT_FALSE(wrote);
  const auto flipped_alone = policy_with_weights(flip, " --check-weights", false);
  EXPECT_EQ(flipped_alone.exit_code, 2) << flipped_alone.output;
  EXPECT_NE(flipped_alone.output.find("checksum mismatch"), std::string::npos) << flipped_alone.output;
  const auto intact = policy_with_weights([](std::vector<uint8_t>&) {}, " --check-weights", false);
  EXPECT_EQ(intact.exit_code, 0) << intact.output;
  EXPECT_NE(intact.output.find("checksum ok"), std::string::npos) << intact.output;
  const auto intact_step = policy_with_weights([](std::vector<uint8_t>&) {}, " --check-weights");
  EXPECT_EQ(intact_step.exit_code, 0) << intact_step.output;
  EXPECT_NE(intact_step.output.find("weights checksum ok"), std::string::npos) << intact_step.output;
  const auto reserved = policy_with_weights([](std::vector<uint8_t>& b) { b[50] = 1; });
  EXPECT_EQ(reserved.exit_code, 2);
  EXPECT_NE(reserved.output.find("header byte 50 is not zero"), std::string::npos) << reserved.output;
  const auto truncated = policy_with_weights([](std::vector<uint8_t>& b) { b.erase(b.end() - 100, b.end()); });
  EXPECT_EQ(truncated.exit_code, 2);
  EXPECT_NE(truncated.output.find("truncated"), std::string::npos) << truncated.output;
  const auto magic = policy_with_weights([](std::vector<uint8_t>& b) { b[0] = 'X'; });
  EXPECT_NE(magic.output.find("bad magic"), std::string::npos) << magic.output;
  const auto version = policy_with_weights([](std::vector<uint8_t>& b) { b[8] = 9; });
  EXPECT_NE(version.output.find("format version 9, this runtime reads version 2"), std::string::npos) << version.output;
  const auto older = policy_with_weights([](std::vector<uint8_t>& b) { b[8] = 1; });
  EXPECT_EQ(older.exit_code, 2);
  EXPECT_NE(older.output.find("format version 1 (written by an older loopvla), this runtime reads version 2; regenerate"), std::string::npos) << older.output;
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
  for (const char* bad : {"-1", "two", "1025", "2x"}) {
    const auto threads = run_command(policy + " --inputs " + work("inputs.safetensors") + " -o " + dir.file("o") + " --threads " + bad);
    EXPECT_EQ(threads.exit_code, 2) << bad;
    EXPECT_NE(threads.output.find("--threads must be a whole number within 0..1024, not '" + std::string(bad) + "'"), std::string::npos) << threads.output;
  }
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
