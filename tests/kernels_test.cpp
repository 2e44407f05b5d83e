// Fast kernels against the scalar reference on odd sizes. Tolerance: the fast path accumulates in
// float (blocked), the reference in double, so results agree to a few float ulps of the sums:
// 2e-6 relative to the largest magnitude of the row.
#include <gtest/gtest.h>

#include "tests/test_util.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "runtime/kernels.h"
#include "runtime/random.h"

namespace loopvla {
namespace {

using test::random_values;

// Weights in both layouts linear reads.
struct Weights {
  std::vector<float> plain, packed;
  Weights(std::vector<float> w, int64_t out, int64_t in) : plain(std::move(w)), packed(static_cast<size_t>(kernels::packed_linear_floats(out, in))) {
    kernels::pack_linear_weights(plain.data(), out, in, packed.data());
  }
  kernels::LinearWeights view() const { return {plain.data(), packed.data()}; }
};

double max_relative_to_scale(const std::vector<float>& a, const std::vector<float>& b) {
  double scale = 1e-30, worst = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    scale = std::max(scale, static_cast<double>(std::abs(b[i])));
    worst = std::max(worst, static_cast<double>(std::abs(a[i] - b[i])));
  }
  return worst / scale;
}

TEST(Kernels, LinearFastMatchesReferenceOnOddSizes) {
  for (int64_t rows : {1, 3, 17, 255}) {
    for (int64_t in : {1, 3, 17, 255}) {
      for (int64_t out : {1, 5, 33}) {
        const auto x = random_values(static_cast<size_t>(rows * in), 1);
        const Weights w(random_values(static_cast<size_t>(out * in), 2), out, in);
        const auto bias = random_values(static_cast<size_t>(out), 3);
        std::vector<float> fast(static_cast<size_t>(rows * out)), ref(fast.size());
        kernels::linear(kernels::Mode::kFast, x.data(), rows, in, w.view(), out, bias.data(), fast.data());
        kernels::linear(kernels::Mode::kReference, x.data(), rows, in, w.view(), out, bias.data(), ref.data());
        EXPECT_LE(max_relative_to_scale(fast, ref), 2e-6) << rows << "x" << in << "x" << out;
      }
    }
  }
}

// Generated runtimes and the fused MLP call linear on row blocks; each output element must not
// depend on which tile computed it.
TEST(Kernels, LinearRowsAreIndependentOfBlocking) {
  const int64_t rows = 23, in = 77, out = 37;
  const auto x = random_values(static_cast<size_t>(rows * in), 7);
  const Weights w(random_values(static_cast<size_t>(out * in), 8), out, in);
  std::vector<float> all(static_cast<size_t>(rows * out)), one(static_cast<size_t>(out));
  kernels::linear(kernels::Mode::kFast, x.data(), rows, in, w.view(), out, nullptr, all.data());
  for (int64_t r = 0; r < rows; ++r) {
    kernels::linear(kernels::Mode::kFast, x.data() + r * in, 1, in, w.view(), out, nullptr, one.data());
    for (int64_t o = 0; o < out; ++o) ASSERT_EQ(one[static_cast<size_t>(o)], all[static_cast<size_t>(r * out + o)]) << r << "," << o;
  }
}

TEST(Kernels, GateUpSwigluEqualsLinearThenSiluTimesUp) {
  const int64_t rows = 37, in = 19, f = 11;  // rows span three kSwigluRowBlock blocks
  const auto x = random_values(static_cast<size_t>(rows * in), 9);
  const Weights w(random_values(static_cast<size_t>(2 * f * in), 10), 2 * f, in);
  std::vector<float> both(static_cast<size_t>(rows * 2 * f)), fused(static_cast<size_t>(rows * f));
  std::vector<float> scratch(static_cast<size_t>(kernels::gate_up_swiglu_scratch_floats(f)));
  kernels::gate_up_swiglu(kernels::Mode::kFast, x.data(), rows, in, w.view(), f, nullptr, scratch.data(), fused.data());
  kernels::linear(kernels::Mode::kFast, x.data(), rows, in, w.view(), 2 * f, nullptr, both.data());
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t c = 0; c < f; ++c) {
      float gate = both[static_cast<size_t>(r * 2 * f + c)];
      kernels::silu(&gate, &gate, 1);
      ASSERT_EQ(fused[static_cast<size_t>(r * f + c)], gate * both[static_cast<size_t>(r * 2 * f + f + c)]);
    }
  }
}

// (Quantized weights run on the int8 GEMM: tests/kernels_int8_test.cpp.)

TEST(Kernels, RowKernelsMoveTheRowsAsked) {
  const std::vector<int64_t> ids = {5, 9, 7, 9, 3, 7};
  const int64_t wanted[] = {9, 7};
  int64_t rows[4] = {};
  EXPECT_EQ(kernels::token_positions(ids.data(), 6, wanted, 2, rows, 4), 4);
  EXPECT_EQ(std::vector<int64_t>(rows, rows + 4), (std::vector<int64_t>{1, 2, 3, 5}));
  EXPECT_EQ(kernels::token_positions(ids.data(), 6, wanted, 2, rows, 2), 4);  // counts past capacity
  int64_t types[6];
  const int64_t action[] = {9}, sufficiency[] = {3};
  kernels::token_types(ids.data(), 6, action, 1, sufficiency, 1, types);
  EXPECT_EQ(std::vector<int64_t>(types, types + 6), (std::vector<int64_t>{0, 1, 0, 1, 2, 0}));
  const std::vector<float> base = {0, 1, 2, 3, 4, 5}, values = {10, 11};  // [3, 2]
  std::vector<float> y(6);
  const int64_t at[] = {2};
  EXPECT_TRUE(kernels::scatter_rows(base.data(), 3, 2, values.data(), at, 1, y.data()));
  EXPECT_EQ(y, (std::vector<float>{0, 1, 2, 3, 10, 11}));
  const int64_t outside[] = {3};
  EXPECT_FALSE(kernels::scatter_rows(base.data(), 3, 2, values.data(), outside, 1, y.data()));
  std::vector<float> cols(3);
  kernels::slice_cols(base.data(), 3, 2, 1, 1, cols.data());
  EXPECT_EQ(cols, (std::vector<float>{1, 3, 5}));
  std::vector<float> mean(2);
  kernels::mean_rows(base.data(), 3, 2, mean.data());
  EXPECT_EQ(mean, (std::vector<float>{2, 3}));
  int64_t bad = -1;
  EXPECT_FALSE(kernels::ids_in_range(ids.data(), 6, 8, &bad));
  EXPECT_EQ(bad, 1);
}

// A BF16 table's rows are the high halves of f32 values: floats whose low 16 bits are zero
// (normal, negative, zero, subnormal, infinite, NaN) must come back bit for bit, the same as
// kernels::embed gives from the f32 table.
TEST(Kernels, EmbedBf16GathersTheRowsTheF32TableHas) {
  const std::vector<uint32_t> f32_bits = {0x3f800000u, 0xbfc00000u, 0x00000000u, 0x80000000u, 0x00010000u, 0x7f800000u, 0xff800000u, 0x7fc10000u,
                                          0x42f70000u, 0xc2280000u, 0x3e800000u, 0x80550000u};  // [4, 3]
  const int64_t hidden = 3;
  std::vector<float> table(f32_bits.size());
  std::vector<uint16_t> bf16(f32_bits.size());
  for (size_t i = 0; i < f32_bits.size(); ++i) {
    std::memcpy(&table[i], &f32_bits[i], sizeof(float));
    bf16[i] = static_cast<uint16_t>(f32_bits[i] >> 16);
  }
  const int64_t ids[] = {3, 0, 2, 2, 1};
  std::vector<float> expected(5 * hidden, -7.0f), got(5 * hidden, -7.0f);
  kernels::embed(table.data(), hidden, ids, 5, expected.data());
  kernels::embed_bf16(bf16.data(), hidden, ids, 5, got.data());
  EXPECT_EQ(std::memcmp(expected.data(), got.data(), got.size() * sizeof(float)), 0);
  for (int64_t t = 0; t < 5; ++t) {
    for (int64_t i = 0; i < hidden; ++i) {
      uint32_t bits = 0;
      std::memcpy(&bits, &got[static_cast<size_t>(t * hidden + i)], sizeof bits);
      EXPECT_EQ(bits, f32_bits[static_cast<size_t>(ids[t] * hidden + i)]) << "token " << t << " element " << i;
    }
  }
}

TEST(Kernels, AttentionFastMatchesReferenceOnOddSizes) {
  struct Shape { int64_t q_len, kv_len, q_heads, kv_heads, dim; };
  for (const Shape s : {Shape{1, 1, 1, 1, 2}, Shape{3, 3, 4, 2, 6}, Shape{17, 17, 6, 3, 8}, Shape{255, 255, 8, 2, 16}, Shape{3, 17, 4, 4, 8}}) {
    // Token roles for the structured mask: context..., action x4, sufficiency x3 at the end.
    std::vector<int64_t> types(static_cast<size_t>(s.q_len), kernels::kContextToken);
    for (int64_t i = 0; i < s.q_len; ++i) {
      if (i >= s.q_len - 3) types[static_cast<size_t>(i)] = kernels::kSufficiencyToken;
      else if (i >= s.q_len - 7) types[static_cast<size_t>(i)] = kernels::kActionToken;
    }
    std::vector<kernels::AttentionMask> masks = {{kernels::MaskKind::kNone, nullptr, false}};
    if (s.q_len == s.kv_len) {
      masks.push_back({kernels::MaskKind::kCausal, nullptr, false});
      masks.push_back({kernels::MaskKind::kStructured, types.data(), false});
      masks.push_back({kernels::MaskKind::kStructured, types.data(), true});
    }
    for (const auto& mask : masks) {
      const auto q = random_values(static_cast<size_t>(s.q_len * s.q_heads * s.dim), 4, 2.0f);
      const auto k = random_values(static_cast<size_t>(s.kv_len * s.kv_heads * s.dim), 5, 2.0f);
      const auto v = random_values(static_cast<size_t>(s.kv_len * s.kv_heads * s.dim), 6);
      std::vector<float> fast(static_cast<size_t>(s.q_len * s.q_heads * s.dim)), ref(fast.size());
      std::vector<float> scratch(static_cast<size_t>(kernels::attention_scratch_floats(s.kv_len, s.dim)));
      const float scale = 1.0f / std::sqrt(static_cast<float>(s.dim));
      kernels::attention(kernels::Mode::kFast, q.data(), k.data(), v.data(), s.q_len, s.kv_len, s.q_heads, s.kv_heads, s.dim, s.dim, scale, mask, fast.data(), scratch.data());
      kernels::attention(kernels::Mode::kReference, q.data(), k.data(), v.data(), s.q_len, s.kv_len, s.q_heads, s.kv_heads, s.dim, s.dim, scale, mask, ref.data(), nullptr);
      EXPECT_LE(max_relative_to_scale(fast, ref), 2e-6) << s.q_len << " tokens, mask " << static_cast<int>(mask.kind);
    }
  }
}

// A score that overflowed (inf - inf = NaN) must surface as NaN, not as a plausible weight.
TEST(Kernels, AttentionPropagatesNaN) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<float> q = {nan, 0, 1, 0}, k = {1, 0, 1, 0}, v = {7, 8, -1, -2};
  std::vector<float> out(4), scratch(static_cast<size_t>(kernels::attention_scratch_floats(2, 2)));
  kernels::attention(kernels::Mode::kFast, q.data(), k.data(), v.data(), 2, 2, 1, 1, 2, 2, 1.0f, {kernels::MaskKind::kCausal, nullptr, false}, out.data(), scratch.data());
  EXPECT_TRUE(std::isnan(out[0]));
  EXPECT_FALSE(std::isnan(out[2])) << "the second query does not read the NaN";
}

TEST(Kernels, CausalAttentionFirstTokenSeesOnlyItself) {
  const std::vector<float> q = {1, 0, 5, 5}, k = {1, 0, 3, 3}, v = {7, 8, -1, -2};
  std::vector<float> out(4), scratch(static_cast<size_t>(kernels::attention_scratch_floats(2, 2)));
  kernels::attention(kernels::Mode::kFast, q.data(), k.data(), v.data(), 2, 2, 1, 1, 2, 2, 1.0f, {kernels::MaskKind::kCausal, nullptr, false}, out.data(), scratch.data());
  EXPECT_FLOAT_EQ(out[0], 7.0f);
  EXPECT_FLOAT_EQ(out[1], 8.0f);
}

TEST(Kernels, StructuredMaskFollowsLoopVlaRules) {
  using kernels::kActionToken, kernels::kContextToken, kernels::kSufficiencyToken;
  // [txt, txt, act, act, suf, suf] and a StarVLA-style [txt, act, txt, suf, suf] layout.
  const std::vector<int64_t> paper = {kContextToken, kContextToken, kActionToken, kActionToken, kSufficiencyToken, kSufficiencyToken};
  const kernels::AttentionMask causal_actions{kernels::MaskKind::kStructured, paper.data(), false};
  const kernels::AttentionMask oft{kernels::MaskKind::kStructured, paper.data(), true};
  EXPECT_TRUE(mask_allows(causal_actions, 2, 0));   // action sees text
  EXPECT_FALSE(mask_allows(causal_actions, 2, 3));  // ... not a later action token
  EXPECT_TRUE(mask_allows(oft, 2, 3));              // unless bidirectional
  EXPECT_TRUE(mask_allows(causal_actions, 4, 5));   // sufficiency sees every sufficiency token
  EXPECT_TRUE(mask_allows(causal_actions, 5, 0));   // and everything before it
  const std::vector<int64_t> star = {kContextToken, kSufficiencyToken, kContextToken, kActionToken};
  const kernels::AttentionMask m{kernels::MaskKind::kStructured, star.data(), false};
  EXPECT_FALSE(mask_allows(m, 2, 1));  // no other token sees a sufficiency token
  EXPECT_FALSE(mask_allows(m, 3, 1));
  EXPECT_TRUE(mask_allows(m, 1, 1));
}

TEST(Kernels, RmsNormMatchesDefinition) {
  const std::vector<float> x = {3, -4, 0, 0}, gamma = {1, 2, 3, 4};
  std::vector<float> y(4);
  kernels::rms_norm(x.data(), 1, 4, gamma.data(), 0.0, y.data());
  // rms = sqrt((9 + 16) / 4) = 2.5
  EXPECT_FLOAT_EQ(y[0], 3 / 2.5f);
  EXPECT_FLOAT_EQ(y[1], 2 * -4 / 2.5f);
}

TEST(Kernels, RopeRotatesPairsByPositionTimesFrequency) {
  kernels::RopeParams p;
  p.theta = 100.0;
  p.head_dim = 4;
  const int64_t positions[] = {0, 3};
  std::vector<float> cos_t(4), sin_t(4);
  kernels::rope_tables(p, positions, 2, cos_t.data(), sin_t.data());
  // Pair 1 frequency: 100^(-2/4) = 0.1; position 3 -> angle 0.3.
  EXPECT_FLOAT_EQ(cos_t[2 + 1], static_cast<float>(std::cos(0.3)));
  EXPECT_FLOAT_EQ(sin_t[2 + 0], static_cast<float>(std::sin(3.0)));
  std::vector<float> x = {1, 2, 3, 4, 1, 2, 3, 4};  // [seq 2, heads 1, dim 4]
  kernels::rope_apply(x.data(), 2, 1, 4, cos_t.data(), sin_t.data());
  EXPECT_FLOAT_EQ(x[0], 1.0f);  // position 0 is the identity
  EXPECT_FLOAT_EQ(x[4 + 0], static_cast<float>(1 * std::cos(3.0) - 3 * std::sin(3.0)));
  EXPECT_FLOAT_EQ(x[4 + 2], static_cast<float>(3 * std::cos(3.0) + 1 * std::sin(3.0)));
}

TEST(Kernels, InterleavedMropeAssignsPairsRoundRobin) {
  kernels::RopeParams p;
  p.theta = 10000.0;
  p.head_dim = 12;  // 6 pairs, sections t 2, h 2, w 2: pairs t h w t h w
  p.mrope_section = {2, 2, 2};
  p.mrope_interleaved = true;
  const int64_t positions[] = {5, 7, 11};  // one token: t=5, h=7, w=11
  std::vector<float> cos_t(6), sin_t(6);
  kernels::rope_tables(p, positions, 1, cos_t.data(), sin_t.data());
  double inv[6];
  kernels::rope_inverse_frequencies(p, inv);
  const int64_t axis_pos[] = {5, 7, 11, 5, 7, 11};
  for (size_t j = 0; j < 6; ++j) EXPECT_FLOAT_EQ(sin_t[j], static_cast<float>(std::sin(static_cast<double>(axis_pos[j]) * inv[j]))) << j;
}

TEST(Kernels, ActivationsMatchDefinitions) {
  const std::vector<float> x = {-3.0f, -0.5f, 0.0f, 0.7f, 4.0f};
  std::vector<float> y(x.size());
  kernels::silu(x.data(), y.data(), 5);
  for (size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(y[i], x[i] / (1 + std::exp(-static_cast<double>(x[i]))), 1e-6);
  kernels::gelu(x.data(), y.data(), 5);
  for (size_t i = 0; i < x.size(); ++i) EXPECT_NEAR(y[i], 0.5 * x[i] * (1 + std::erf(x[i] / std::sqrt(2.0))), 1e-6);
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

TEST(Kernels, RopeTableLookupEqualsComputingAndFallsBackPastTheTable) {
  kernels::RopeParams p;
  p.theta = 5e6;
  p.head_dim = 12;
  p.mrope_section = {2, 2, 2};
  p.mrope_interleaved = true;
  kernels::RopeParams flat = p;
  flat.mrope_section.clear();
  const int64_t rows = 16;
  std::vector<int64_t> table_positions(rows);
  for (int64_t i = 0; i < rows; ++i) table_positions[static_cast<size_t>(i)] = i;
  std::vector<float> cos_table(rows * 6), sin_table(rows * 6);
  kernels::rope_tables(flat, table_positions.data(), rows, cos_table.data(), sin_table.data());
  const std::vector<int64_t> positions = {0, 5, 15, 3, 9, 40, 7, 2, 16};  // [3, 3]: 40 and 16 lie past the table
  std::vector<float> want_cos(18), want_sin(18), got_cos(18), got_sin(18);
  kernels::rope_tables(p, positions.data(), 3, want_cos.data(), want_sin.data());
  kernels::rope_tables_lookup(p, positions.data(), 3, cos_table.data(), sin_table.data(), rows, got_cos.data(), got_sin.data());
  EXPECT_EQ(got_cos, want_cos);
  EXPECT_EQ(got_sin, want_sin);
}

}  // namespace
}  // namespace loopvla
