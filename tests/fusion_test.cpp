// fuse_qkv and fuse_gate_up on their own: the structure after the pass, the refusals of their
// legality checks, and numbers within 1e-6 relative of the unfused graph. The graphs use
// deliberately uninformative node names: matching is on structure.
#include <gtest/gtest.h>

#include <cmath>

#include "graph/builder.h"
#include "graph/constants.h"
#include "graph/verifier.h"
#include "interpreter/interpreter.h"
#include "passes/passes.h"
#include "runtime/error.h"
#include "runtime/random.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

ValueId random_weight(Graph& g, const std::string& name, std::vector<int64_t> shape, uint64_t seed) {
  SplitMix64 rng(seed);
  auto values = std::make_shared<std::vector<float>>(static_cast<size_t>(shape[0] * (shape.size() > 1 ? shape[1] : 1)));
  for (float& v : *values) v = static_cast<float>(static_cast<double>(rng.next() % 2001) / 1000.0 - 1.0);
  return add_constant(g, name, DType::kF32, std::move(shape), values);
}

int count_kind(const Graph& g, OpKind kind) {
  int n = 0;
  for (ValueId id : g.top()) n += g.node(id).kind == kind;
  return n;
}

HostTensor input_rows(int64_t rows, int64_t cols) {
  SplitMix64 rng(11);
  std::vector<float> v(static_cast<size_t>(rows * cols));
  for (float& x : v) x = static_cast<float>(static_cast<double>(rng.next() % 2001) / 500.0 - 2.0);
  return HostTensor::floats({rows, cols}, v);
}


HostTensor run(const Graph& g, const std::map<std::string, HostTensor>& inputs) { return Interpreter(g).run(inputs, {}).at("y"); }

enum class QkvVariant { kPlain, kQAlsoAnOutput, kKvFromAnotherInput, kBiasOnlyOnQ };

// attention(heads(q(x)), heads(k(x)), heads(v(x))) with q 2 heads of 4, k/v 1 head of 4.
Graph attention_graph(QkvVariant variant) {
  Graph g;
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 8}});
  const ValueId other = b.input("other", {DType::kF32, {kSeqDim, 8}});
  const ValueId kv_in = variant == QkvVariant::kKvFromAnotherInput ? other : x;
  const ValueId q_bias = variant == QkvVariant::kBiasOnlyOnQ ? random_weight(g, "bq", {8}, 4) : kNoValue;
  const ValueId q = b.linear(x, random_weight(g, "wq", {8, 8}, 1), q_bias, "p1");
  const ValueId k = b.linear(kv_in, random_weight(g, "wk", {4, 8}, 2), kNoValue, "p2");
  const ValueId v = b.linear(kv_in, random_weight(g, "wv", {4, 8}, 3), kNoValue, "p3");
  const ValueId a = b.op(OpKind::kAttention, {b.reshape(q, {kSeqDim, 2, 4}, "r1"), b.reshape(k, {kSeqDim, 1, 4}, "r2"), b.reshape(v, {kSeqDim, 1, 4}, "r3")},
                         {{"scale", 0.5}, {"mask", std::string("causal")}}, "sdpa");
  g.outputs().emplace_back("y", b.reshape(a, {kSeqDim, 8}, "merge"));
  if (variant == QkvVariant::kQAlsoAnOutput) g.outputs().emplace_back("q", q);
  return g;
}

std::map<std::string, HostTensor> attention_inputs() { return {{"x", input_rows(5, 8)}, {"other", input_rows(5, 8)}}; }

TEST(FuseQkv, ProjectionsOfOneAttentionBecomeOneLinearAndSlices) {
  Graph g = attention_graph(QkvVariant::kPlain);
  const HostTensor before = run(g, attention_inputs());
  fuse_qkv(g);
  verify_graph(g);
  ASSERT_EQ(count_kind(g, OpKind::kLinear), 1);
  ASSERT_EQ(count_kind(g, OpKind::kSliceCols), 3);
  std::vector<std::pair<int64_t, int64_t>> slices;
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kLinear) {
      EXPECT_EQ(g.node(n.operands[1]).type.dims, (std::vector<int64_t>{16, 8})) << "q, k, v rows stacked";
    }
    if (n.kind == OpKind::kSliceCols) {
      EXPECT_EQ(g.node(n.operands[0]).kind, OpKind::kLinear);
      slices.emplace_back(attr_int(n, "start"), attr_int(n, "count"));
    }
  }
  EXPECT_EQ(slices, (std::vector<std::pair<int64_t, int64_t>>{{0, 8}, {8, 4}, {12, 4}}));
  EXPECT_LE(test::max_relative_error(before, run(g, attention_inputs())), 1e-6);
}

TEST(FuseQkv, RefusesProjectionsThatCannotStack) {
  for (const QkvVariant variant : {QkvVariant::kQAlsoAnOutput, QkvVariant::kKvFromAnotherInput, QkvVariant::kBiasOnlyOnQ}) {
    Graph g = attention_graph(variant);
    ValueId attention = kNoValue;
    for (ValueId id : g.top()) {
      if (g.node(id).kind == OpKind::kAttention) attention = id;
    }
    const Users users(g);
    const auto projections = qkv_projections_of(g, attention);
    ASSERT_TRUE(projections.has_value()) << "the pattern is there";
    EXPECT_FALSE(qkv_fusion_legal(g, users, *projections)) << static_cast<int>(variant);
    fuse_qkv(g);
    verify_graph(g);
    EXPECT_EQ(count_kind(g, OpKind::kLinear), 3) << static_cast<int>(variant);
    EXPECT_EQ(count_kind(g, OpKind::kSliceCols), 0) << static_cast<int>(variant);
  }
}

enum class GateUpVariant { kPlain, kGateAlsoAnOutput, kUpFromAnotherInput, kNotSilu };

// down(silu(gate(x)) * up(x)) with a hidden width of 6.
Graph swiglu_graph(GateUpVariant variant) {
  Graph g;
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 8}});
  const ValueId other = b.input("other", {DType::kF32, {kSeqDim, 8}});
  const ValueId gate = b.linear(x, random_weight(g, "wa", {6, 8}, 5), random_weight(g, "ba", {6}, 6), "m1");
  const ValueId up = b.linear(variant == GateUpVariant::kUpFromAnotherInput ? other : x, random_weight(g, "wb", {6, 8}, 7),
                              random_weight(g, "bb", {6}, 8), "m2");
  const ValueId act = b.op(variant == GateUpVariant::kNotSilu ? OpKind::kRelu : OpKind::kSilu, {gate}, {}, "m3");
  const ValueId product = b.mul(act, up, "m4");
  g.outputs().emplace_back("y", b.linear(product, random_weight(g, "wc", {8, 6}, 9), kNoValue, "m5"));
  if (variant == GateUpVariant::kGateAlsoAnOutput) g.outputs().emplace_back("gate", gate);
  return g;
}

TEST(FuseGateUp, SwigluBecomesOneFusedProjection) {
  Graph g = swiglu_graph(GateUpVariant::kPlain);
  const HostTensor before = run(g, attention_inputs());
  fuse_gate_up(g);
  verify_graph(g);
  EXPECT_EQ(count_kind(g, OpKind::kGateUpSwiglu), 1);
  EXPECT_EQ(count_kind(g, OpKind::kLinear), 1) << "only the down projection is left";
  EXPECT_EQ(count_kind(g, OpKind::kSilu), 0);
  EXPECT_EQ(count_kind(g, OpKind::kMul), 0);
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind != OpKind::kGateUpSwiglu) continue;
    EXPECT_EQ(g.node(n.operands[1]).type.dims, (std::vector<int64_t>{12, 8})) << "gate rows, then up rows";
    ASSERT_EQ(n.operands.size(), 3u);
    EXPECT_EQ(g.node(n.operands[2]).type.dims, (std::vector<int64_t>{12}));
    EXPECT_EQ(n.type.dims, (std::vector<int64_t>{kSeqDim, 6}));
  }
  EXPECT_LE(test::max_relative_error(before, run(g, attention_inputs())), 1e-6);
}

TEST(FuseGateUp, RefusesWhatIsNotAPrivateSwiglu) {
  for (const GateUpVariant variant : {GateUpVariant::kGateAlsoAnOutput, GateUpVariant::kUpFromAnotherInput, GateUpVariant::kNotSilu}) {
    Graph g = swiglu_graph(variant);
    ValueId mul = kNoValue;
    for (ValueId id : g.top()) {
      if (g.node(id).kind == OpKind::kMul) mul = id;
    }
    const auto projections = gate_up_projections_of(g, mul);
    if (variant == GateUpVariant::kNotSilu) {
      EXPECT_FALSE(projections.has_value()) << "relu(gate) * up is not SwiGLU";
    } else {
      ASSERT_TRUE(projections.has_value()) << static_cast<int>(variant);
      EXPECT_FALSE(gate_up_fusion_legal(g, Users(g), *projections)) << static_cast<int>(variant);
    }
    fuse_gate_up(g);
    verify_graph(g);
    EXPECT_EQ(count_kind(g, OpKind::kGateUpSwiglu), 0) << static_cast<int>(variant);
    EXPECT_EQ(count_kind(g, OpKind::kLinear), 3) << static_cast<int>(variant);
  }
}

}  // namespace
}  // namespace loopvla
