// The C API every generated runtime shares (runtime/policy_api.cpp), compiled here against a
// hand-written model (tests/policy_api/policy.h and the model half below): argument and recipe
// checks with their messages, recipe parsing, open failures, and the tensor specs by index. The
// generated projects' end-to-end checks are in codegen_test.cpp.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "policy.h"
#include "runtime/policy_model.h"
#include "test_util.h"

namespace loopvla::policy {
namespace {

constexpr uint64_t kTestLayoutHash = 0x5eed5eed5eed5eedull;

constexpr TensorSpec kTestInputs[] = {
    {"input_ids", POLICY_I64, 1, {kSeqLenDim}},
    {"features", POLICY_F32, 2, {kSeqLenDim, 2}},
};
constexpr TensorSpec kTestOutputs[] = {
    {"hidden_states", POLICY_F32, 2, {kSeqLenDim, 2}},
    {"halting_s", POLICY_F32, 1, {kIterationsDim}},
    {"remaining", POLICY_F32, 1, {kIterationsPlusOneDim}},
    {"selected_iteration", POLICY_I64, 0, {}},
};

// What the test model's forward does: the scores it feeds the halting rule, or a throw.
std::vector<double> g_scores = {0.1, 0.2, 0.3};
bool g_forward_throws = false;

struct TestModel final : policy_handle {
  TestModel(const char* path, int threads) : policy_handle(path, threads, kModel) {}
  float hidden[POLICY_MAX_SEQ_LEN * 2] = {};
  float s[POLICY_MAX_ITERATIONS] = {};
  float remaining[POLICY_MAX_ITERATIONS + 1] = {};
};

// The test model's threaded-kernel scratch: 100 floats a thread, so the sizing is visible.
int64_t test_context_scratch(int threads) { return 100 * threads; }

}  // namespace

const ModelInfo kModel = {
    .max_seq_len = POLICY_MAX_SEQ_LEN,
    .iterations = POLICY_MAX_ITERATIONS,
    .default_recipe = {POLICY_RECIPE_ADAPTIVE, 0, 0.5},
    .selection = {},
    .layout_hash = kTestLayoutHash,
    .arena_bytes = 256,
    .scratch_floats = 150,
    .context_scratch_floats = test_context_scratch,
    .decoded_floats = 0,
    .inputs = kTestInputs,
    .alternatives = {},
    .outputs = kTestOutputs,
};

std::unique_ptr<policy_handle> open_model(const char* weights_path, int threads) { return std::make_unique<TestModel>(weights_path, threads); }

int forward(policy_handle& handle, const policy_inputs& in, const HaltingRecipe& recipe, policy_outputs& out) {
  if (g_forward_throws) throw std::runtime_error("the test model threw");
  if (in.input_ids[0] < 0) return handle.fail("token id %lld is negative", static_cast<long long>(in.input_ids[0]));
  TestModel& h = static_cast<TestModel&>(handle);
  std::memcpy(h.hidden, in.features, static_cast<size_t>(in.seq_len) * 2 * sizeof(float));
  h.halting.reset(recipe);
  for (int64_t it = 0; it < POLICY_MAX_ITERATIONS; ++it) {
    h.halting.push(g_scores[static_cast<size_t>(it)]);
    if (h.halting.should_stop()) break;
  }
  h.halting.finish();
  for (size_t i = 0; i < h.halting.s().size(); ++i) h.s[i] = static_cast<float>(h.halting.s()[i]);
  for (size_t i = 0; i < h.halting.remaining().size(); ++i) h.remaining[i] = static_cast<float>(h.halting.remaining()[i]);
  out.shape_seq_len = in.seq_len;
  out.shape_iterations = h.halting.iterations();
  out.hidden_states = h.hidden;
  out.halting_s = h.s;
  out.remaining = h.remaining;
  out.selected_iteration = h.halting.selected();
  return 0;
}

const void* input_data(const policy_inputs& in, int index) { return index == 0 ? static_cast<const void*>(in.input_ids) : in.features; }

void set_input(policy_inputs& in, int index, const void* data) {
  if (index == 0) in.input_ids = static_cast<const int64_t*>(data);
  if (index == 1) in.features = static_cast<const float*>(data);
}

const void* output_data(const policy_outputs& out, int index) {
  switch (index) {
    case 0: return out.hidden_states;
    case 1: return out.halting_s;
    case 2: return out.remaining;
    case 3: return &out.selected_iteration;
    default: return nullptr;
  }
}

namespace {

// A packed weights file the test model accepts: a valid header over `payload_bytes` zero bytes.
std::string write_weights(const test::ScratchDir& dir, uint64_t layout_hash, size_t payload_bytes = 64) {
  std::vector<std::byte> payload(payload_bytes);
  std::byte header[64];
  packed_weights_header(layout_hash, payload.size(), packed_weights_checksum(payload.data(), payload.size()), header);
  std::vector<uint8_t> bytes(64 + payload.size());
  std::memcpy(bytes.data(), header, 64);
  const std::string path = dir.file("weights.bin");
  test::write_bytes(path, bytes);
  return path;
}

// An open test model and inputs of S tokens, every one set.
struct Step : ::testing::Test {
  void SetUp() override {
    g_scores = {0.1, 0.2, 0.3};
    g_forward_throws = false;
    char error[256] = "";
    handle = policy_open(write_weights(dir, kTestLayoutHash).c_str(), 1, error, sizeof error);
    ASSERT_NE(handle, nullptr) << error;
    in.seq_len = 4;
    ASSERT_EQ(policy_set_input(&in, 0, ids.data()), 0);
    ASSERT_EQ(policy_set_input(&in, 1, features.data()), 0);
  }
  void TearDown() override { policy_close(handle); }
  int step(const policy_recipe* recipe = nullptr) { return policy_step(handle, &in, recipe, &out); }
  std::string error() const { return policy_last_error(handle); }

  test::ScratchDir dir;
  policy_handle* handle = nullptr;
  std::vector<int64_t> ids = {1, 2, 3, 4};
  std::vector<float> features = {1, 2, 3, 4, 5, 6, 7, 8};
  policy_inputs in{};
  policy_outputs out{};
};

TEST_F(Step, RunsTheModelAndResolvesOutputShapesAfterTheStep) {
  const policy_recipe fixed = {POLICY_RECIPE_FIXED, 2, 0.0};
  ASSERT_EQ(step(&fixed), 0) << error();
  EXPECT_EQ(out.shape_iterations, 2);
  EXPECT_EQ(out.selected_iteration, 2);
  ASSERT_EQ(policy_output_count(), 4);
  const policy_tensor hidden = policy_output(&out, 0);
  EXPECT_STREQ(hidden.name, "hidden_states");
  ASSERT_EQ(hidden.rank, 2);
  EXPECT_EQ(hidden.shape[0], 4);
  EXPECT_EQ(hidden.shape[1], 2);
  EXPECT_EQ(static_cast<const float*>(hidden.data)[7], 8.0f);
  EXPECT_EQ(policy_output(&out, 1).shape[0], 2);
  EXPECT_EQ(policy_output(&out, 2).shape[0], 3);  // r(1) .. r(3)
  const policy_tensor selected = policy_output(&out, 3);
  EXPECT_EQ(selected.dtype, POLICY_I64);
  EXPECT_EQ(selected.rank, 0);
  EXPECT_EQ(*static_cast<const int64_t*>(selected.data), 2);
  EXPECT_EQ(policy_output(&out, 4).name, nullptr);
  EXPECT_EQ(policy_output(&out, -1).name, nullptr);
  EXPECT_EQ(policy_output(nullptr, 0).name, nullptr);
}

TEST_F(Step, WithoutARecipeUsesTheModelsDefault) {
  g_scores = {0.6, 0.2, 0.3};  // adaptive:0.5 stops after the first iteration (p1 = 0.6)
  ASSERT_EQ(step(), 0) << error();
  EXPECT_EQ(out.shape_iterations, 1);
  const policy_recipe d = policy_default_recipe();
  EXPECT_EQ(d.kind, POLICY_RECIPE_ADAPTIVE);
  EXPECT_EQ(d.theta, 0.5);
}

TEST_F(Step, RefusesBadArgumentsNamingWhatIsWrong) {
  EXPECT_EQ(policy_step(nullptr, &in, nullptr, &out), 1);
  EXPECT_STREQ(policy_last_error(nullptr), "no handle");
  EXPECT_EQ(policy_step(handle, nullptr, nullptr, &out), 1);
  EXPECT_EQ(error(), "policy_step: inputs and outputs must not be null");
  EXPECT_EQ(policy_step(handle, &in, nullptr, nullptr), 1);
  in.seq_len = 0;
  EXPECT_EQ(step(), 1);
  EXPECT_EQ(error(), "sequence length 0 is outside 1..16 (the bound the code was generated for)");
  in.seq_len = 17;
  EXPECT_EQ(step(), 1);
  EXPECT_NE(error().find("sequence length 17 is outside 1..16"), std::string::npos);
  in.seq_len = 4;
  in.features = nullptr;
  EXPECT_EQ(step(), 1);
  EXPECT_EQ(error(), "input 'features' is not set");
}

TEST_F(Step, RefusesBadRecipes) {
  // (Every value in policy_recipe_kind's range is an enumerator now: no unknown kind to pass.)
  for (double tau : {-0.1, 1.5}) {
    const policy_recipe remaining = {POLICY_RECIPE_REMAINING, 0, tau};
    EXPECT_EQ(step(&remaining), 1);
    EXPECT_EQ(error(), "recipe remaining: tau must be in [0, 1]");
  }
  for (int64_t k : {0, 4}) {
    const policy_recipe fixed = {POLICY_RECIPE_FIXED, k, 0.0};
    EXPECT_EQ(step(&fixed), 1);
    EXPECT_EQ(error(), "recipe fixed:" + std::to_string(k) + ": k must be within 1..3");
  }
  for (double theta : {0.0, 1.5, std::nan("")}) {
    const policy_recipe adaptive = {POLICY_RECIPE_ADAPTIVE, 0, theta};
    EXPECT_EQ(step(&adaptive), 1) << theta;
    EXPECT_EQ(error(), "recipe adaptive: theta must be in (0, 1]");
  }
  const policy_recipe last = {POLICY_RECIPE_ADAPTIVE, 0, 1.0};
  EXPECT_EQ(step(&last), 0) << error();
}

TEST_F(Step, ReportsTheModelsFailuresAndExceptions) {
  ids[0] = -5;
  EXPECT_EQ(step(), 1);
  EXPECT_EQ(error(), "token id -5 is negative");
  ids[0] = 1;
  g_forward_throws = true;
  EXPECT_EQ(step(), 1);
  EXPECT_EQ(error(), "the test model threw");
  g_forward_throws = false;
  EXPECT_EQ(step(), 0) << error();
}

TEST(PolicyApi, ParsesRecipesWithinTheModelsBound) {
  policy_recipe r{};
  char error[128] = "";
  ASSERT_EQ(policy_parse_recipe("fixed:2", &r, error, sizeof error), 0) << error;
  EXPECT_EQ(r.kind, POLICY_RECIPE_FIXED);
  EXPECT_EQ(r.fixed_iteration, 2);
  ASSERT_EQ(policy_parse_recipe("optimal", &r, error, sizeof error), 0) << error;
  EXPECT_EQ(r.kind, POLICY_RECIPE_OPTIMAL);
  ASSERT_EQ(policy_parse_recipe("adaptive", &r, error, sizeof error), 0) << error;
  EXPECT_EQ(r.kind, POLICY_RECIPE_ADAPTIVE);
  EXPECT_EQ(r.theta, 0.68);
  ASSERT_EQ(policy_parse_recipe("adaptive:0.9", &r, error, sizeof error), 0) << error;
  EXPECT_EQ(r.theta, 0.9);
  EXPECT_EQ(policy_parse_recipe("fixed:4", &r, error, sizeof error), 1);
  EXPECT_NE(std::string(error).find("1..3"), std::string::npos) << error;
  EXPECT_EQ(policy_parse_recipe("sometimes", &r, error, sizeof error), 1);
  EXPECT_NE(std::string(error).find("sometimes"), std::string::npos) << error;
  EXPECT_EQ(policy_parse_recipe(nullptr, &r, error, sizeof error), 1);
  EXPECT_EQ(policy_parse_recipe("optimal", nullptr, error, sizeof error), 1);
  EXPECT_STREQ(error, "policy_parse_recipe: recipe must not be null");
  EXPECT_EQ(policy_parse_recipe("bogus", &r, nullptr, 0), 1);  // no room for the reason: still refused
}

TEST(PolicyApi, InputSpecsComeFromTheModelsTable) {
  ASSERT_EQ(policy_input_count(), 2);
  const policy_tensor features = policy_input_spec(1);
  EXPECT_STREQ(features.name, "features");
  EXPECT_EQ(features.dtype, POLICY_F32);
  ASSERT_EQ(features.rank, 2);
  EXPECT_EQ(features.shape[0], -1);  // S
  EXPECT_EQ(features.shape[1], 2);
  EXPECT_EQ(features.data, nullptr);
  EXPECT_EQ(policy_input_spec(2).name, nullptr);
  EXPECT_EQ(policy_input_spec(-1).name, nullptr);
  policy_inputs in{};
  const int64_t ids[1] = {3};
  EXPECT_EQ(policy_set_input(&in, 0, ids), 0);
  EXPECT_EQ(in.input_ids, ids);
  EXPECT_EQ(policy_set_input(&in, 2, ids), 1);
  EXPECT_EQ(policy_set_input(nullptr, 0, ids), 1);
}

TEST(PolicyApi, OpenRefusesMissingAndForeignWeightsWithTheReason) {
  test::ScratchDir dir;
  char error[256] = "";
  EXPECT_EQ(policy_open(dir.file("absent.bin").c_str(), 0, error, sizeof error), nullptr);
  EXPECT_NE(std::string(error).find("absent.bin"), std::string::npos) << error;
  EXPECT_EQ(policy_open(write_weights(dir, kTestLayoutHash + 1).c_str(), 0, error, sizeof error), nullptr);
  EXPECT_NE(std::string(error).find("packed for a different model"), std::string::npos) << error;
  EXPECT_EQ(policy_open(nullptr, 0, error, sizeof error), nullptr);
  EXPECT_STREQ(error, "policy_open: the weights path must not be null");
  EXPECT_EQ(policy_open(dir.file("absent.bin").c_str(), 0, nullptr, 0), nullptr);
}

// Open reads the header only; the payload's checksum is policy_verify_weights': a flipped payload
// byte opens, then fails verification by name (file and field), and an intact payload passes.
TEST(PolicyApi, VerifyWeightsFindsAFlippedPayloadByteThatOpenLeavesUnread) {
  test::ScratchDir dir;
  const std::string path = write_weights(dir, kTestLayoutHash, 4096);
  char error[256] = "";
  policy_handle* intact = policy_open(path.c_str(), 1, error, sizeof error);
  ASSERT_NE(intact, nullptr) << error;
  EXPECT_EQ(policy_verify_weights(intact, error, sizeof error), 0) << error;
  policy_close(intact);
  auto bytes = test::read_bytes(path);
  bytes[64 + 1234] ^= 0x01;
  test::write_bytes(path, bytes);
  policy_handle* flipped = policy_open(path.c_str(), 1, error, sizeof error);
  ASSERT_NE(flipped, nullptr) << error;
  EXPECT_EQ(policy_verify_weights(flipped, error, sizeof error), 1);
  EXPECT_NE(std::string(error).find("weights file " + path + ": checksum mismatch"), std::string::npos) << error;
  EXPECT_NE(std::string(error).find("the file is corrupt"), std::string::npos) << error;
  policy_close(flipped);
  EXPECT_EQ(policy_verify_weights(nullptr, error, sizeof error), 1);
  EXPECT_STREQ(error, "policy_verify_weights: the handle must not be null");
  bytes[64 + 1234] ^= 0x01;
  bytes[63] = 7;  // a reserved header byte
  test::write_bytes(path, bytes);
  EXPECT_EQ(policy_open(path.c_str(), 1, error, sizeof error), nullptr);
  EXPECT_NE(std::string(error).find("header byte 63 is not zero (reserved)"), std::string::npos) << error;
}

TEST(PolicyApi, OpenRefusesBadThreadCounts) {
  test::ScratchDir dir;
  const std::string weights = write_weights(dir, kTestLayoutHash);
  char error[256] = "";
  EXPECT_EQ(policy_open(weights.c_str(), -1, error, sizeof error), nullptr);
  EXPECT_STREQ(error, "policy_open: threads must be 0 (the CPUs this process may run on) or more, not -1");
  EXPECT_EQ(policy_open(weights.c_str(), ThreadPool::kMaxThreads + 1, error, sizeof error), nullptr);
  EXPECT_NE(std::string(error).find("is above 1024"), std::string::npos) << error;
  EXPECT_EQ(policy_threads(nullptr), 0);
}

// The pool is made at open with the count asked for (0: the default), and the one scratch buffer
// is sized for it: the larger of the single-threaded need (150) and the threaded one (100 a thread).
TEST(PolicyApi, OpenMakesThePoolAndSizesTheScratchForIt) {
  test::ScratchDir dir;
  const std::string weights = write_weights(dir, kTestLayoutHash);
  char error[256] = "";
  for (const int threads : {1, 2, 3}) {
    policy_handle* h = policy_open(weights.c_str(), threads, error, sizeof error);
    ASSERT_NE(h, nullptr) << error;
    EXPECT_EQ(policy_threads(h), threads);
    EXPECT_EQ(h->context.pool, h->pool.get());
    EXPECT_EQ(h->context.threads(), threads);
    EXPECT_EQ(h->scratch_floats, std::max<int64_t>(150, 100 * threads));
    EXPECT_EQ(h->context.scratch, h->scratch);
    EXPECT_EQ(h->context.scratch_floats, h->scratch_floats);
    policy_close(h);
  }
  policy_handle* h = policy_open(weights.c_str(), 0, error, sizeof error);
  ASSERT_NE(h, nullptr) << error;
  EXPECT_EQ(policy_threads(h), ThreadPool::default_threads());
  policy_close(h);
}

TEST(PolicyApi, TheArenaAndScratchAreAlignedForTheMemoryPlanAndTheKernels) {
  test::ScratchDir dir;
  char error[256] = "";
  policy_handle* h = policy_open(write_weights(dir, kTestLayoutHash).c_str(), 2, error, sizeof error);
  ASSERT_NE(h, nullptr) << error;
  EXPECT_EQ(reinterpret_cast<uintptr_t>(h->arena) % kArenaAlignment, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(h->scratch) % kArenaAlignment, 0u);
  policy_close(h);
}

}  // namespace
}  // namespace loopvla::policy
