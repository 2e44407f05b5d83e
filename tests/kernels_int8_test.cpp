// The int8 x int8 GEMM (runtime/kernels/gemm_int8.inc) against references written here, apart
// from the kernel:
//   - the activation codes equal this file's own reading of the scheme (kernels.h), exactly;
//   - outputs equal a float64 evaluation of the same scheme, sum over k of (q - z) * code * s_w *
//     s_x + bias, to 2e-6 of sum |terms| (the kernel's only roundings: one float conversion per
//     segment sum and a few f32 fused multiply-adds);
//   - against the f32 GEMM on the dequantized weights, the error of quantizing x is within budget
//     (relative RMS <= 1e-2 on random data: a uniform 8-bit code of the row's range);
//   - bits independent of the thread count (1, 2, 3 and the single-threaded call with its small
//     panel scratch, which computes rows in blocks) and of the ISA path.
#include <gtest/gtest.h>

#include "tests/test_util.h"

#include <cmath>
#include <cstring>
#include <memory>
#include <vector>

#include "runtime/kernels.h"
#include "runtime/random.h"
#include "runtime/thread_pool.h"

namespace loopvla {
namespace {

using test::same_bits;

using kernels::Mode;

std::vector<float> random_values(size_t n, uint64_t seed, float scale = 1.0f, float offset = 0.0f) {
  SplitMix64 rng(seed);
  std::vector<float> v(n);
  for (float& x : v) x = offset + scale * rng.uniform_pm1();
  return v;
}

// The scheme as kernels.h states it, written out again: range with 0, s = range / 255, codes
// nearbyint(x / s) + z clamped to 0..255 (in f32, through inv = 1 / s).
struct RowCodes {
  std::vector<int> q;
  float s = 1.0f;
  int z = 0;
};
RowCodes reference_codes(const float* x, int64_t in) {
  float lo = 0.0f, hi = 0.0f;
  for (int64_t k = 0; k < in; ++k) {
    lo = std::min(lo, x[k]);
    hi = std::max(hi, x[k]);
  }
  RowCodes c;
  c.s = hi - lo > 0.0f ? (hi - lo) / 255.0f : 1.0f;
  const float inv = 1.0f / c.s;
  c.z = static_cast<int>(std::nearbyint(-lo * inv));
  for (int64_t k = 0; k < in; ++k) {
    const float t = std::nearbyint(x[k] * inv) + static_cast<float>(c.z);
    c.q.push_back(static_cast<int>(std::min(255.0f, std::max(0.0f, t))));
  }
  return c;
}

// A quantized weight: the quantize pass's payload form, its plain signed codes and scales.
struct QuantizedWeight {
  int bits;
  int64_t out, in, group;
  std::vector<uint8_t> payload, codes;
  std::vector<int> code;  // [out, in] signed
  std::vector<float> scale, scales, plain, packed, panel_scratch;
  QuantizedWeight(int b, int64_t o, int64_t i, int64_t g, uint64_t seed) : bits(b), out(o), in(i), group(b == 8 ? i : g) {
    SplitMix64 rng(seed);
    const int max_code = bits == 8 ? 127 : 7;
    for (int64_t e = 0; e < out * in; ++e) code.push_back(static_cast<int>(rng.next() % static_cast<uint64_t>(2 * max_code + 1)) - max_code);
    payload.assign(static_cast<size_t>(out * in * bits / 8), 0);
    for (int64_t e = 0; e < out * in; ++e) {
      const auto u = static_cast<uint8_t>(code[static_cast<size_t>(e)]);
      if (bits == 8) payload[static_cast<size_t>(e)] = u;
      else payload[static_cast<size_t>(e / 2)] |= static_cast<uint8_t>(e % 2 == 0 ? (u & 0xf) : (u & 0xf) << 4);
    }
    scale = random_values(static_cast<size_t>(out * in / group), seed + 1, 0.01f, 0.02f);
    plain.resize(static_cast<size_t>(out * in));
    if (bits == 8) kernels::dequantize_int8(payload.data(), scale.data(), out, in, plain.data());
    else kernels::dequantize_int4(payload.data(), scale.data(), out, in, group, plain.data());
    packed.resize(static_cast<size_t>(kernels::packed_linear_floats(out, in)));
    kernels::pack_linear_weights(plain.data(), out, in, packed.data());
    codes.resize(static_cast<size_t>(kernels::quantized_panel_code_bytes(out, in, bits)));
    scales.resize(static_cast<size_t>(kernels::quantized_panel_scale_floats(out, in, group)));
    kernels::pack_quantized_linear(payload.data(), scale.data(), out, in, bits, group, codes.data(), scales.data());
    panel_scratch.resize(static_cast<size_t>(kernels::quantized_panel_scratch_floats(in)));
  }
  kernels::LinearWeights quantized() {
    kernels::LinearWeights w;
    w.plain = plain.data();
    w.quantized = {codes.data(), scales.data(), bits, group, panel_scratch.data()};
    return w;
  }
  kernels::LinearWeights dense() const { return {plain.data(), packed.data()}; }
};

struct Case {
  int bits;
  int64_t rows, in, out, group;
};
// Odd sizes: in not a multiple of 4, several int8 segments (in > 2048), partial panels and tiles,
// rows past the single-threaded call's row block (300 rows at in 130).
const Case kCases[] = {{8, 13, 77, 70, 0}, {8, 7, 4500, 33, 0}, {8, 300, 130, 96, 0}, {4, 29, 640, 150, 32},
                       {4, 6, 256, 64, 128}, {4, 50, 2176, 40, 64}, {8, 1, 2048, 5, 0}};

// y of the float64 reference: sum over k of (q - z) * code * s_w[group] * s_x + bias.
std::vector<double> reference_y(const QuantizedWeight& w, const std::vector<float>& x, int64_t rows, const std::vector<float>& bias,
                                std::vector<double>* magnitude) {
  std::vector<double> y(static_cast<size_t>(rows * w.out));
  magnitude->assign(y.size(), 0.0);
  for (int64_t r = 0; r < rows; ++r) {
    const RowCodes c = reference_codes(x.data() + r * w.in, w.in);
    for (int64_t o = 0; o < w.out; ++o) {
      double sum = bias[static_cast<size_t>(o)], mag = std::abs(sum);
      for (int64_t k = 0; k < w.in; ++k) {
        const double term = static_cast<double>(c.q[static_cast<size_t>(k)] - c.z) * w.code[static_cast<size_t>(o * w.in + k)] *
                            w.scale[static_cast<size_t>(o * (w.in / w.group) + k / w.group)] * c.s;
        sum += term;
        mag += std::abs(term);
      }
      y[static_cast<size_t>(r * w.out + o)] = sum;
      (*magnitude)[static_cast<size_t>(r * w.out + o)] = mag;
    }
  }
  return y;
}

TEST(KernelsInt8, ActivationCodesFollowTheDocumentedScheme) {
  auto x = random_values(301, 5, 3.0f, 1.0f);  // skewed: lo and hi not symmetric
  x[7] = 0.0f;
  for (kernels::Isa isa : kernels::kAllIsas) {
    if (!kernels::isa_supported(isa)) continue;
    kernels::set_isa(isa);
    std::vector<uint8_t> q(304, 0xaa);
    float s = 0;
    int32_t z = -1;
    kernels::quantize_activation_row(x.data(), 301, q.data(), &s, &z);
    const RowCodes want = reference_codes(x.data(), 301);
    EXPECT_EQ(s, want.s) << kernels::isa_name(isa);
    EXPECT_EQ(z, want.z) << kernels::isa_name(isa);
    for (int64_t k = 0; k < 301; ++k) ASSERT_EQ(q[static_cast<size_t>(k)], want.q[static_cast<size_t>(k)]) << kernels::isa_name(isa) << " k " << k;
    EXPECT_EQ(q[7], z) << "zero is exactly representable";
    for (int64_t k = 301; k < 304; ++k) EXPECT_EQ(q[static_cast<size_t>(k)], 0) << "the padding of the last quad";
  }
  kernels::set_isa(kernels::best_isa());
}

// Rows that probe each step of the scheme, on every path (the AVX-512 paths quantize 16 lanes at
// a time, with a masked tail): ties of the rounding (s = 1, so x * inv lands on k + 0.5), rows
// with no positive or no negative value, signed zeros, NaN (skipped by the range, code 0),
// infinities, and random rows of every length modulo 16.
TEST(KernelsInt8, ActivationCodesAreTheSameOnEveryPathAtTheEdges) {
  const float nan = std::nanf(""), inf = INFINITY;
  std::vector<std::vector<float>> rows = {
      {0.0f, 255.0f, 0.5f, 1.5f, 2.5f, 3.5f, 100.5f, 254.5f, -0.0f, 17.5f, 18.5f, 0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f},
      {-255.0f, -0.5f, -1.5f, -2.5f, -0.0f, -100.5f, -254.5f, -3.5f, -4.5f, -5.5f, -6.5f, -7.5f, -8.5f, -9.5f, -10.5f, -11.5f, -12.5f},
      {nan, 1.0f, -1.0f, nan, 0.25f, -0.75f, nan},
      std::vector<float>(40, 0.0f),
      std::vector<float>(21, -0.0f),
      {inf, 1.0f, -2.0f, 3.0f},
      {-inf, 1.0f, -2.0f, 3.0f},
  };
  for (int64_t n = 1; n <= 48; ++n) rows.push_back(random_values(static_cast<size_t>(n), 100 + static_cast<uint64_t>(n), 2.5f, 0.7f));
  for (kernels::Isa isa : kernels::kAllIsas) {
    if (!kernels::isa_supported(isa)) continue;
    kernels::set_isa(isa);
    for (const auto& x : rows) {
      const auto in = static_cast<int64_t>(x.size());
      std::vector<uint8_t> q(static_cast<size_t>(kernels::quantized_quads(in) * 4), 0xaa);
      float s = 0;
      int32_t z = -1;
      kernels::quantize_activation_row(x.data(), in, q.data(), &s, &z);
      const RowCodes want = reference_codes(x.data(), in);
      ASSERT_EQ(std::memcmp(&s, &want.s, sizeof s), 0) << kernels::isa_name(isa) << " row of " << in << ": scale " << s << " vs " << want.s;
      ASSERT_EQ(z, want.z) << kernels::isa_name(isa) << " row of " << in;
      for (int64_t k = 0; k < in; ++k) {
        ASSERT_EQ(q[static_cast<size_t>(k)], want.q[static_cast<size_t>(k)]) << kernels::isa_name(isa) << " row of " << in << " k " << k << " x " << x[static_cast<size_t>(k)];
      }
      for (auto k = static_cast<size_t>(in); k < q.size(); ++k) ASSERT_EQ(q[k], 0) << "the padding of the last quad";
    }
  }
  kernels::set_isa(kernels::best_isa());
  // The ties round to even, as the scheme says (row 0: s = 1, z = 0; row 1: s = 1, z = 255).
  const RowCodes ties = reference_codes(rows[0].data(), static_cast<int64_t>(rows[0].size()));
  EXPECT_EQ(ties.s, 1.0f);
  EXPECT_EQ((std::vector<int>(ties.q.begin(), ties.q.begin() + 8)), (std::vector<int>{0, 255, 0, 2, 2, 4, 100, 254}));
  const RowCodes negative = reference_codes(rows[1].data(), static_cast<int64_t>(rows[1].size()));
  EXPECT_EQ(negative.z, 255);
  EXPECT_EQ((std::vector<int>(negative.q.begin(), negative.q.begin() + 4)), (std::vector<int>{0, 255, 253, 253}));
}

TEST(KernelsInt8, MatchesAFloat64EvaluationOfTheScheme) {
  for (const Case& c : kCases) {
    QuantizedWeight w(c.bits, c.out, c.in, c.group, static_cast<uint64_t>(c.in + c.out));
    const auto x = random_values(static_cast<size_t>(c.rows * c.in), 9, 2.0f, 0.5f);
    const auto bias = random_values(static_cast<size_t>(c.out), 10);
    std::vector<double> magnitude;
    const std::vector<double> want = reference_y(w, x, c.rows, bias, &magnitude);
    std::vector<float> got(want.size());
    kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.quantized(), c.out, bias.data(), got.data());
    double worst = 0;
    for (size_t i = 0; i < got.size(); ++i) worst = std::max(worst, std::abs(got[i] - want[i]) / magnitude[i]);
    EXPECT_LE(worst, 2e-6) << "int" << c.bits << " " << c.rows << "x" << c.in << "x" << c.out;
  }
}

// The budget of quantizing activations: the int8 GEMM against the f32 GEMM on the same
// (dequantized) weights, relative RMS error <= 1e-2 and no output off by more than 5% of the
// largest one.
TEST(KernelsInt8, ErrorAgainstTheF32GemmIsWithinBudget) {
  for (const Case& c : kCases) {
    QuantizedWeight w(c.bits, c.out, c.in, c.group, static_cast<uint64_t>(c.in * 3 + c.out));
    const auto x = random_values(static_cast<size_t>(c.rows * c.in), 19);
    std::vector<float> f32(static_cast<size_t>(c.rows * c.out)), int8(f32.size());
    kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.dense(), c.out, nullptr, f32.data());
    kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.quantized(), c.out, nullptr, int8.data());
    double err = 0, ref = 0, worst = 0, largest = 0;
    for (size_t i = 0; i < f32.size(); ++i) {
      err += (int8[i] - f32[i]) * static_cast<double>(int8[i] - f32[i]);
      ref += f32[i] * static_cast<double>(f32[i]);
      worst = std::max(worst, static_cast<double>(std::abs(int8[i] - f32[i])));
      largest = std::max(largest, static_cast<double>(std::abs(f32[i])));
    }
    const double relative_rms = std::sqrt(err / ref);
    EXPECT_LE(relative_rms, 1e-2) << "int" << c.bits << " " << c.rows << "x" << c.in << "x" << c.out;
    EXPECT_GT(relative_rms, 1e-5) << "activations were quantized";
    EXPECT_LE(worst, 0.05 * largest);
  }
}

TEST(KernelsInt8, SameBitsForEveryThreadCountPathAndRowBlock) {
  std::vector<std::unique_ptr<ThreadPool>> pools;
  for (int t = 1; t <= 3; ++t) pools.push_back(std::make_unique<ThreadPool>(t));
  for (const Case& c : kCases) {
    QuantizedWeight w(c.bits, c.out, c.in, c.group, 77);
    const auto x = random_values(static_cast<size_t>(c.rows * c.in), 29, 1.5f);
    const auto bias = random_values(static_cast<size_t>(c.out), 30);
    kernels::set_isa(kernels::Isa::kPortable);
    std::vector<float> want(static_cast<size_t>(c.rows * c.out));
    kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.quantized(), c.out, bias.data(), want.data());
    for (kernels::Isa isa : kernels::kAllIsas) {
      if (!kernels::isa_supported(isa)) continue;
      kernels::set_isa(isa);
      std::vector<float> single(want.size());
      kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.quantized(), c.out, bias.data(), single.data());
      EXPECT_TRUE(same_bits(want, single)) << kernels::isa_name(isa) << " int" << c.bits << " " << c.rows << "x" << c.in << "x" << c.out;
      for (const auto& pool : pools) {
        std::vector<float> scratch(static_cast<size_t>(kernels::linear_context_scratch_floats(c.rows, c.in, pool->size()))), got(want.size());
        kernels::linear(Mode::kFast, x.data(), c.rows, c.in, w.quantized(), c.out, bias.data(), got.data(),
                        {pool.get(), scratch.data(), static_cast<int64_t>(scratch.size())});
        EXPECT_TRUE(same_bits(want, got)) << kernels::isa_name(isa) << " threads " << pool->size() << " int" << c.bits << " " << c.rows << "x" << c.in;
      }
    }
  }
  kernels::set_isa(kernels::best_isa());
}

// A row of zeros: scale 1, zero point 0, every sum 0, so y is the bias exactly; and the fused
// projection computes the same bits as its linear followed by silu(gate) * up.
TEST(KernelsInt8, ZeroRowsGiveTheBiasAndSwigluReusesTheGemm) {
  QuantizedWeight w(8, 64, 96, 0, 3);
  const int64_t rows = 20, f = 32;
  auto x = random_values(static_cast<size_t>(rows * 96), 4);
  std::fill(x.begin(), x.begin() + 96, 0.0f);
  const auto bias = random_values(64, 5);
  std::vector<float> y(static_cast<size_t>(rows * 64));
  kernels::linear(Mode::kFast, x.data(), rows, 96, w.quantized(), 64, bias.data(), y.data());
  for (int64_t o = 0; o < 64; ++o) EXPECT_EQ(y[static_cast<size_t>(o)], bias[static_cast<size_t>(o)]);
  std::vector<float> gate = y, want(static_cast<size_t>(rows * f)), got(want.size());
  for (int64_t r = 0; r < rows; ++r) {
    float* g = gate.data() + r * 64;
    kernels::silu(g, g, f);
    kernels::mul(g, g + f, want.data() + r * f, f);
  }
  std::vector<float> scratch(static_cast<size_t>(kernels::gate_up_swiglu_scratch_floats(f)));
  kernels::gate_up_swiglu(Mode::kFast, x.data(), rows, 96, w.quantized(), f, bias.data(), scratch.data(), got.data());
  EXPECT_TRUE(same_bits(want, got));
}

}  // namespace
}  // namespace loopvla
