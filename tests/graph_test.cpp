// The IR: text round trips, the verifier's rules, loops in the interpreter, DCE.
#include <gtest/gtest.h>

#include <algorithm>

#include "interpreter/model_inputs.h"
#include "graph/builder.h"
#include "graph/text_format.h"
#include "graph/verifier.h"
#include "importer/decoder_graph.h"
#include "importer/model_loader.h"
#include "pipeline/synth.h"
#include "passes/pass_manager.h"
#include "passes/memory_plan.h"
#include "passes/passes.h"
#include "runtime/error.h"
#include "interpreter/float_buffers.h"
#include "interpreter/interpreter.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

// Parses `text` into a graph sharing `source`'s weight table.
Graph reparse(const Graph& source, const std::string& text) {
  Graph g;
  for (const auto& [name, ref] : source.weights()) g.add_weight(name, ref);
  parse_graph(text, g);
  verify_graph(g);
  return g;
}

void expect_round_trip(const Graph& g) {
  const std::string text = print_graph(g);
  const Graph back = reparse(g, text);
  EXPECT_EQ(print_graph(back), text);
  EXPECT_EQ(back.outputs().size(), g.outputs().size());
}

TEST(GraphText, EveryFixtureAndSynthGraphRoundTrips) {
  for (const char* name : {"qwen3", "qwen2", "smollm2", "llama_sharded"}) {
    const Graph g = load_graph(test::data_path(std::string("hf-tiny/") + name));
    expect_round_trip(g);
  }
  test::ScratchDir dir;
  for (const char* arch : {"qwen3", "qwen2", "llama", "qwen3-vl"}) {
    write_synthetic_checkpoint(synth_preset_config("tiny", arch), {DType::kBF16, 1}, dir.file(arch));
    expect_round_trip(load_graph(dir.file(arch)));
  }
}

// A generated weight (produced while written) has no resident values: readers refuse it instead
// of reading an empty span; resident weights convert to f32 from any float dtype.
TEST(Graph, GeneratedWeightsHaveNoResidentValues) {
  const std::vector<uint16_t> bf16 = {0x3f80, 0xc000};  // 1, -2
  const WeightRef resident{DType::kBF16, {2}, std::as_bytes(std::span(bf16))};
  EXPECT_EQ(weight_floats(resident), (std::vector<float>{1.0f, -2.0f}));
  WeightRef generated{DType::kF32, {2}, {}, nullptr, [](const ByteSink&) {}};
  EXPECT_THROW(resident_bytes(generated), std::logic_error);
  EXPECT_THROW(weight_floats(generated), std::logic_error);
}

// h -> loop 3 x (h + linear(h)) -> out, with the iteration's hidden state also yielded per iteration.
Graph residual_loop_graph(const std::vector<float>& weight, int64_t bound) {
  Graph g;
  g.add_weight("w", WeightRef{DType::kF32, {2, 2}, std::as_bytes(std::span(weight))});
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 2}});
  const ValueId w = b.weight("w");
  // An optional attribute the op table declares rides along (undeclared ones are rejected).
  const auto args = b.begin_loop({x}, bound, {{"sufficiency_head", std::string("none")}}, "loop");
  const ValueId next = b.add(args[0], b.linear(args[0], w, kNoValue, "body.proj"), "body.out");
  b.mark(next, "body");
  const ValueId loop = b.end_loop({next, next});
  g.outputs().emplace_back("final", b.loop_result(loop, 0, "final"));
  g.outputs().emplace_back("per_iteration", b.loop_result(loop, 1, "per_iteration"));
  verify_graph(g);
  return g;
}

TEST(GraphText, LoopGraphRoundTripsWithItsRegion) {
  const std::vector<float> w = {0.5f, 0.0f, 0.25f, 1.0f};
  const Graph g = residual_loop_graph(w, 3);
  const std::string text = print_graph(g);
  EXPECT_NE(text.find("loop(%0) {bound = 3, carried = 1, sufficiency_head = \"none\"}"), std::string::npos) << text;
  EXPECT_NE(text.find("  yield("), std::string::npos);
  expect_round_trip(g);
}

TEST(Interpreter, LoopRunsTheBodyBoundTimesAndStacksPerIterationOutputs) {
  const std::vector<float> w = {0.5f, 0.0f, 0.25f, 1.0f};
  const Graph g = residual_loop_graph(w, 3);
  RunOptions options;
  options.mark_all = true;
  const auto out = Interpreter(g).run({{"x", HostTensor::floats({1, 2}, {1.0f, 2.0f})}}, options);
  // Hand-unrolled: h + h W^T with W = [[0.5, 0], [0.25, 1]]: (a, b) -> (1.5a, 0.25a + 2b).
  std::vector<float> h = {1.0f, 2.0f};
  std::vector<float> stacked;
  for (int i = 0; i < 3; ++i) {
    h = {1.5f * h[0], 0.25f * h[0] + 2.0f * h[1]};
    stacked.insert(stacked.end(), h.begin(), h.end());
  }
  EXPECT_EQ(out.at("final").f32, h);
  EXPECT_EQ(out.at("per_iteration").shape, (std::vector<int64_t>{3, 1, 2}));
  EXPECT_EQ(out.at("per_iteration").f32, stacked);
  EXPECT_EQ(out.at("body.iter2").f32, std::vector<float>(stacked.begin() + 2, stacked.begin() + 4));
}

TEST(GraphVerifier, RejectsBrokenGraphs) {
  const std::vector<float> w = {0.5f, 0.0f, 0.25f, 1.0f};
  const std::string good = print_graph(residual_loop_graph(w, 3));
  struct Case {
    std::string from, to, expected;
  };
  const std::vector<Case> cases = {
      {"add(%3, %5)", "add(%3, %7)", "is not defined"},                       // use before definition
      {": f32[S, 2] \"body.out\"", ": f32[S, 3] \"body.out\"", "declared type f32[S, 3]"},
      {"bound = 3", "bound = 0", "bound must be within 1..2^20"},
      {"weight @w : f32[2, 2]", "weight @w : f32[2, 3]", "weight @w is f32[2, 2]"},
      {"weight @w", "weight @missing", "not in the weight table"},
      {"  yield(%6, %6)\n", "", "must end with yield"},
      {"output \"final\" = %7", "output \"final\" = %6", "not defined at top level"},
      {"carried = 1", "carried = 2", "carried does not match"},
  };
  for (const Case& c : cases) {
    std::string text = good;
    const size_t at = text.find(c.from);
    ASSERT_NE(at, std::string::npos) << c.from << " in\n" << text;
    text.replace(at, c.from.size(), c.to);
    Graph g;
    g.add_weight("w", WeightRef{DType::kF32, {2, 2}, std::as_bytes(std::span(w))});
    try {
      parse_graph(text, g);
      verify_graph(g);
      ADD_FAILURE() << "accepted: " << c.from << " -> " << c.to;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(c.expected), std::string::npos) << c.from << ": " << e.what();
    }
  }
}

// `precision` is the one graph attribute with a schema (f32 | bf16): the interpreter and codegen act on it.
TEST(GraphVerifier, ChecksThePrecisionAttribute) {
  const std::vector<float> w = {0.5f, 0.0f, 0.25f, 1.0f};
  const std::string good = print_graph(residual_loop_graph(w, 3));
  const auto verify_with = [&](const std::string& line) {
    Graph g;
    g.add_weight("w", WeightRef{DType::kF32, {2, 2}, std::as_bytes(std::span(w))});
    std::string text = good;
    text.insert(text.find('\n', text.find("seq_bound")) + 1, line + "\n");
    parse_graph(text, g);
    verify_graph(g);
  };
  EXPECT_NO_THROW(verify_with("graph_attr precision = \"bf16\""));
  EXPECT_NO_THROW(verify_with("graph_attr precision = \"f32\""));
  for (const auto& [line, expected] : std::vector<std::pair<std::string, std::string>>{
           {"graph_attr precision = \"fp16\"", "graph attribute precision must be \"f32\" or \"bf16\", not \"fp16\""},
           {"graph_attr precision = 16", "graph attribute precision must be \"f32\" or \"bf16\", not a number or list"}}) {
    try {
      verify_with(line);
      ADD_FAILURE() << "accepted: " << line;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  }
}

TEST(GraphText, ParserErrorsNameTheLine) {
  Graph g;
  try {
    parse_graph("loopvla.graph 1\nseq_bound = 8\n%0 = frobnicate() : f32[S]\n", g);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("line 3: unknown op 'frobnicate'"), std::string::npos) << e.what();
  }
  Graph h;
  EXPECT_THROW(parse_graph("loopvla.graph 2\n", h), InputError);
  Graph k;
  EXPECT_THROW(parse_graph("loopvla.graph 1\n%0 = input() {name = \"x\"} : q9[S]\n", k), InputError);
}

TEST(Passes, DeadCodeEliminationDropsUnusedNodesAndWeights) {
  Graph g = load_graph(test::data_path("hf-tiny/qwen2"));
  g.outputs().erase(g.outputs().begin() + 1);  // drop logits: lm_head becomes dead
  const size_t weights_before = g.weights().size();
  PassManager pm;
  pm.add(find_pass("dce"));
  pm.run(g, PassOptions{});
  EXPECT_EQ(g.weights().size(), weights_before - 1);
  EXPECT_EQ(g.find_weight("lm_head.weight"), nullptr);
  for (ValueId id : g.top()) EXPECT_NE(g.node(id).name, "lm_head");
  EXPECT_THROW(find_pass("nope"), InputError);
}

// The interpreter's kept buffers: a buffer taken and given back is lent again (the same storage)
// for a request it fits and at most doubles, zeroed or as it was; buffers it did not lend, and
// small ones, are freed.
TEST(FloatBuffers, LendsBackWhatItKeptAndFreesWhatItDidNotLend) {
  FloatBuffers buffers;
  std::vector<float> big = buffers.take(100000);
  ASSERT_EQ(big.size(), 100000u);
  EXPECT_TRUE(std::all_of(big.begin(), big.end(), [](float v) { return v == 0.0f; }));
  big[5] = 3.0f;
  const float* storage = big.data();
  buffers.give(std::move(big));
  std::vector<float> stale = buffers.take(90000, FloatBuffers::Contents::kStale);
  EXPECT_EQ(stale.data(), storage);
  EXPECT_EQ(stale.size(), 90000u);
  EXPECT_EQ(stale[5], 3.0f) << "kStale leaves the contents";
  buffers.give(std::move(stale));
  std::vector<float> zeros = buffers.take(100000);
  EXPECT_EQ(zeros.data(), storage);
  EXPECT_EQ(zeros[5], 0.0f);
  std::vector<float> larger = buffers.take(200000);
  EXPECT_NE(larger.data(), storage) << "a kept buffer too small is not lent";
  std::vector<float> foreign(100000, 1.0f);
  const float* foreign_storage = foreign.data();
  buffers.give(std::move(foreign));
  buffers.give(std::move(zeros));
  buffers.give(std::move(larger));
  std::vector<float> next = buffers.take(100000);
  EXPECT_NE(next.data(), foreign_storage) << "a buffer it did not lend is freed, not kept";
  EXPECT_EQ(next.data(), storage) << "the smallest kept buffer that fits";
  buffers.give(std::move(next));
  const std::vector<float> small = buffers.take(40000);
  EXPECT_NE(small.data(), storage) << "not a buffer over twice the size asked for";
  const std::vector<float> half = buffers.take(60000);
  EXPECT_EQ(half.data(), storage);
}

TEST(Interpreter, BadInputsAreNamed) {
  const Graph g = load_graph(test::data_path("hf-tiny/qwen3"));
  const Interpreter interp(g);
  auto run_with = [&](std::map<std::string, HostTensor> inputs) -> std::string {
    try {
      complete_inputs(g, inputs);
      interp.run(inputs, {});
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  EXPECT_NE(run_with({{"input_ids", HostTensor::ints({2}, {1, 99})}}).find("token id 99 at position 1 is outside the vocabulary of 13"), std::string::npos);
  EXPECT_NE(run_with({}).find("'input_ids' must be given"), std::string::npos);
  EXPECT_NE(run_with({{"input_ids", HostTensor::ints({17}, std::vector<int64_t>(17, 1))}}).find("sequence length 17 is outside 1..16"), std::string::npos);
  EXPECT_NE(run_with({{"input_ids", HostTensor::ints({2}, {1, 2})}, {"position_ids", HostTensor::ints({3}, {0, 1, 2})}}).find("sequence length 3"), std::string::npos);
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

// x -> rms_norm(γ) -> linear(W) twice (the second a duplicate for CSE).
Graph norm_linear_graph(const std::vector<float>& gamma, const std::vector<float>& w) {
  Graph g;
  g.add_weight("gamma", WeightRef{DType::kF32, {4}, std::as_bytes(std::span(gamma)), nullptr});
  g.add_weight("w", WeightRef{DType::kF32, {3, 4}, std::as_bytes(std::span(w)), nullptr});
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 4}});
  const ValueId n = b.rms_norm(x, b.weight("gamma"), 1e-6, "norm");
  const ValueId y1 = b.linear(n, b.weight("w"), kNoValue, "proj");
  const ValueId y2 = b.linear(n, b.weight("w"), kNoValue, "proj_again");
  g.outputs().emplace_back("y", b.add(y1, y2, "sum"));
  return g;
}

std::vector<float> run_x(const Graph& g) {
  return Interpreter(g).run({{"x", HostTensor::floats({2, 4}, {0.3f, -1.7f, 2.2f, 0.9f, 5.0f, 0.1f, -0.6f, 1.3f})}}, {}).at("y").f32;
}

TEST(Passes, GammaFoldsOnlyWhereExactAndIsThenBitIdentical) {
  const std::vector<float> w = {0.11f, -0.37f, 0.52f, 0.9f, 1.3f, -0.05f, 0.77f, -0.66f, 0.21f, 0.34f, -1.1f, 0.08f};
  const std::vector<float> powers = {1.0f, 2.0f, 0.5f, 0.25f};
  Graph g = norm_linear_graph(powers, w);
  const auto before = run_x(g);
  fold_norm_gamma(g);
  verify_graph(g);
  EXPECT_NE(g.find_weight("w.gamma_folded"), nullptr);
  EXPECT_NE(g.find_weight("gamma.ones"), nullptr);
  EXPECT_EQ(run_x(g), before) << "a power-of-two fold is exact";
  const std::vector<float> arbitrary = {1.1f, 0.93f, 1.07f, 0.99f};
  Graph h = norm_linear_graph(arbitrary, w);
  fold_norm_gamma(h);
  EXPECT_EQ(h.find_weight("w.gamma_folded"), nullptr) << "an inexact fold is not made";
}

TEST(Passes, CseMergesIdenticalNodes) {
  const std::vector<float> w(12, 0.5f), gamma(4, 1.1f);
  Graph g = norm_linear_graph(gamma, w);
  const auto before = run_x(g);
  eliminate_common_subexpressions(g);
  eliminate_dead_code(g);
  verify_graph(g);
  int linears = 0;
  for (ValueId id : g.top()) linears += g.node(id).kind == OpKind::kLinear;
  EXPECT_EQ(linears, 1);
  EXPECT_EQ(run_x(g), before);
}

// residual = x + y; normed = rms_norm(residual); out = normed + residual (both results used).
// `bias_add` makes the first add a broadcast (not fusable).
Graph residual_norm_graph(const std::vector<float>& gamma, const std::vector<float>& bias, bool bias_add) {
  Graph g;
  g.add_weight("gamma", WeightRef{DType::kF32, {4}, std::as_bytes(std::span(gamma)), nullptr});
  g.add_weight("bias", WeightRef{DType::kF32, {4}, std::as_bytes(std::span(bias)), nullptr});
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 4}});
  const ValueId residual = b.add(x, bias_add ? b.weight("bias") : b.rms_norm(x, b.weight("gamma"), 1e-5, "pre"), "residual");
  const ValueId normed = b.rms_norm(residual, b.weight("gamma"), 1e-6, "norm");
  g.outputs().emplace_back("y", b.add(normed, residual, "out"));
  return g;
}

TEST(Passes, ResidualAddAndNormFuseOnlyWhereLegalAndStayBitIdentical) {
  const std::vector<float> gamma = {1.1f, 0.93f, 1.07f, 0.99f}, bias = {0.1f, -0.2f, 0.3f, 0.0f};
  Graph g = residual_norm_graph(gamma, bias, false);
  const auto before = run_x(g);
  ValueId add = kNoValue, norm = kNoValue;
  for (ValueId id : g.top()) {
    if (g.node(id).name == "residual") add = id;
    if (g.node(id).name == "norm") norm = id;
  }
  EXPECT_TRUE(add_norm_fusion_legal(g, add, norm));
  EXPECT_FALSE(add_norm_fusion_legal(g, norm, add)) << "operands swapped";
  fuse_add_rms_norm(g);
  verify_graph(g);
  int fused = 0, companions = 0, norms = 0;
  for (ValueId id : g.top()) {
    fused += g.node(id).kind == OpKind::kAddRmsNorm;
    companions += g.node(id).kind == OpKind::kFusedNorm;
    norms += g.node(id).kind == OpKind::kRmsNorm;
  }
  EXPECT_EQ(fused, 1);
  EXPECT_EQ(companions, 1);
  EXPECT_EQ(norms, 1) << "only 'pre' is left: it reads the input, not an add";
  EXPECT_EQ(run_x(g), before) << "the fused kernel runs the same arithmetic";
  expect_round_trip(g);
  const MemoryPlan plan = plan_memory(g, 8);  // the companion is written with its add: both live then
  EXPECT_GT(plan.arena_bytes, 0);

  Graph broadcast = residual_norm_graph(gamma, bias, true);
  fuse_add_rms_norm(broadcast);
  for (ValueId id : broadcast.top()) EXPECT_NE(broadcast.node(id).kind, OpKind::kAddRmsNorm) << "a broadcast add is not fused";
}

}  // namespace
}  // namespace loopvla
