// The threaded kernels (runtime/exec_context.h) and the bf16 GEMM: bit-identical to the
// single-threaded calls for 1, 2 and 3 threads, the f32 GEMM equal to the plain fused multiply-add
// chain, the AVX512-BF16 path equal to the portable one, and bf16 accuracy against a double
// reference.
#include <gtest/gtest.h>

#include "tests/test_util.h"

#include <cmath>
#include <cstring>
#include <functional>
#include <memory>
#include <vector>

#include "runtime/dtype.h"
#include "runtime/kernels.h"
#include "runtime/random.h"
#include "runtime/thread_pool.h"

namespace loopvla {
namespace {

using test::random_values;
using test::same_bits;

using kernels::Mode;

// Pools of 1, 2 and 3 threads, each with a scratch buffer of `floats`.
struct Contexts {
  std::vector<std::unique_ptr<ThreadPool>> pools;
  std::vector<std::vector<float>> scratch;
  explicit Contexts(const std::function<int64_t(int)>& floats) {
    for (int t = 1; t <= 3; ++t) {
      pools.push_back(std::make_unique<ThreadPool>(t));
      scratch.emplace_back(static_cast<size_t>(floats(t)));
    }
  }
  kernels::ExecContext operator[](int i) {
    return {pools[static_cast<size_t>(i)].get(), scratch[static_cast<size_t>(i)].data(), static_cast<int64_t>(scratch[static_cast<size_t>(i)].size())};
  }
};

struct Problem {
  int64_t rows, in, out;
  std::vector<float> x, w, bias, packed;
  Problem(int64_t r, int64_t i, int64_t o)
      : rows(r), in(i), out(o), x(random_values(static_cast<size_t>(r * i), 11)), w(random_values(static_cast<size_t>(o * i), 12, 0.1f)),
        bias(random_values(static_cast<size_t>(o), 13)), packed(static_cast<size_t>(kernels::packed_linear_floats(o, i))) {
    kernels::pack_linear_weights(w.data(), out, in, packed.data());
  }
  kernels::LinearWeights view() const { return {w.data(), packed.data()}; }
};

const std::vector<std::vector<int64_t>> kShapes = {{37, 1100, 97}, {6, 512, 64}, {13, 2049, 33}, {50, 300, 200}};

TEST(KernelsThreaded, ThreadPoolRunsEveryIndexOnceInFixedChunks) {
  for (int threads = 1; threads <= 3; ++threads) {
    ThreadPool pool(threads);
    std::vector<int> owner(1000, -1);
    pool.parallel_for(1000, [&](int64_t begin, int64_t end, int t) {
      for (int64_t i = begin; i < end; ++i) owner[static_cast<size_t>(i)] = t;
    });
    for (int64_t i = 0; i < 1000; ++i) {
      const int t = owner[static_cast<size_t>(i)];
      ASSERT_GE(t, 0);
      EXPECT_GE(i, ThreadPool::chunk_begin(1000, t, threads));
      EXPECT_LT(i, ThreadPool::chunk_begin(1000, t + 1, threads));
    }
  }
}

// The blocked, threaded f32 GEMM gives the single-threaded call's bits, which are the plain FMA
// chain over k plus bias (on CPUs with FMA, which the ISA kernels are built for here).
TEST(KernelsThreaded, LinearIsTheSameBitsForAnyThreadCount) {
  for (const auto& s : kShapes) {
    const Problem p(s[0], s[1], s[2]);
    Contexts contexts([&](int t) { return kernels::linear_context_scratch_floats(p.rows, p.in, t); });
    std::vector<float> single(static_cast<size_t>(p.rows * p.out));
    kernels::linear(Mode::kFast, p.x.data(), p.rows, p.in, p.view(), p.out, p.bias.data(), single.data());
    for (int i = 0; i < 3; ++i) {
      std::vector<float> y(single.size());
      kernels::linear(Mode::kFast, p.x.data(), p.rows, p.in, p.view(), p.out, p.bias.data(), y.data(), contexts[i]);
      ASSERT_TRUE(same_bits(single, y)) << p.rows << "x" << p.in << "x" << p.out << " threads " << i + 1;
    }
    if (!__builtin_cpu_supports("fma")) continue;
    for (int64_t r = 0; r < p.rows; ++r) {
      for (int64_t o = 0; o < p.out; ++o) {
        float acc = 0;
        for (int64_t k = 0; k < p.in; ++k) acc = std::fma(p.x[static_cast<size_t>(r * p.in + k)], p.w[static_cast<size_t>(o * p.in + k)], acc);
        ASSERT_EQ(single[static_cast<size_t>(r * p.out + o)], acc + p.bias[static_cast<size_t>(o)]) << r << "," << o;
      }
    }
  }
}

// (The int8 GEMM's thread counts: tests/kernels_int8_test.cpp.)

TEST(KernelsThreaded, GateUpSwigluIsTheSingleThreadedBits) {
  const int64_t rows = 300, in = 130, f = 70;  // rows span two context blocks
  const Problem p(rows, in, 2 * f);
  std::vector<float> scratch(static_cast<size_t>(kernels::gate_up_swiglu_scratch_floats(f))), want(static_cast<size_t>(rows * f));
  kernels::gate_up_swiglu(Mode::kFast, p.x.data(), rows, in, p.view(), f, p.bias.data(), scratch.data(), want.data());
  Contexts contexts([&](int t) { return kernels::gate_up_swiglu_context_scratch_floats(rows, in, f, t); });
  for (int i = 0; i < 3; ++i) {
    std::vector<float> got(want.size());
    kernels::gate_up_swiglu(Mode::kFast, p.x.data(), rows, in, p.view(), f, p.bias.data(), got.data(), contexts[i]);
    ASSERT_TRUE(same_bits(want, got)) << "threads " << i + 1;
  }
}

TEST(KernelsThreaded, AttentionIsTheSingleThreadedBits) {
  const int64_t len = 41, q_heads = 6, head_dim = 16;
  for (int64_t kv_heads : {int64_t{1}, int64_t{2}, int64_t{6}}) {
    const auto q = random_values(static_cast<size_t>(len * q_heads * head_dim), 31);
    const auto k = random_values(static_cast<size_t>(len * kv_heads * head_dim), 32);
    const auto v = random_values(static_cast<size_t>(len * kv_heads * head_dim), 33);
    std::vector<int64_t> types(static_cast<size_t>(len), kernels::kContextToken);
    for (int64_t i = len - 6; i < len; ++i) types[static_cast<size_t>(i)] = i < len - 3 ? kernels::kActionToken : kernels::kSufficiencyToken;
    for (const kernels::AttentionMask& mask : {kernels::AttentionMask{kernels::MaskKind::kCausal, nullptr, false},
                                               kernels::AttentionMask{kernels::MaskKind::kStructured, types.data(), true}}) {
      std::vector<float> scratch(static_cast<size_t>(kernels::attention_scratch_floats(len, head_dim))), want(q.size());
      kernels::attention(Mode::kFast, q.data(), k.data(), v.data(), len, len, q_heads, kv_heads, head_dim, head_dim, 0.25f, mask, want.data(),
                         scratch.data());
      Contexts contexts([&](int t) { return kernels::attention_context_scratch_floats(len, head_dim, t); });
      for (int i = 0; i < 3; ++i) {
        std::vector<float> got(want.size());
        kernels::attention(Mode::kFast, q.data(), k.data(), v.data(), len, len, q_heads, kv_heads, head_dim, head_dim, 0.25f, mask, got.data(),
                           contexts[i]);
        ASSERT_TRUE(same_bits(want, got)) << "kv heads " << kv_heads << " threads " << i + 1;
      }
    }
  }
}

// bf16: both packings agree, the fast path (AVX512-BF16 where built) equals the portable one for
// every thread count, and the single-threaded signature (portable) too.
TEST(KernelsThreaded, Bf16GemmIsTheSameBitsOnEveryPathAndThreadCount) {
  std::printf("bf16 GEMM path: %s\n", kernels::bf16_gemm_uses_avx512() ? "AVX512-BF16" : "portable");
  for (const auto& s : kShapes) {
    Problem p(s[0], s[1], s[2]);
    p.x[3] = 1e-40f;  // a denormal input: read as zero by both paths
    std::vector<uint16_t> packed(static_cast<size_t>(kernels::packed_bf16_linear_elements(p.out, p.in))), from_bits(packed.size());
    kernels::pack_bf16_linear_weights(p.w.data(), p.out, p.in, packed.data());
    std::vector<uint16_t> rounded(p.w.size());
    for (size_t i = 0; i < rounded.size(); ++i) rounded[i] = f32_to_bf16(p.w[i]);
    kernels::pack_bf16_linear_weights(rounded.data(), p.out, p.in, from_bits.data());
    ASSERT_EQ(packed, from_bits);
    kernels::LinearWeights w;
    w.bf16 = packed.data();
    std::vector<float> portable(static_cast<size_t>(p.rows * p.out));
    kernels::linear(Mode::kFast, p.x.data(), p.rows, p.in, w, p.out, p.bias.data(), portable.data());
    Contexts contexts([&](int t) { return kernels::linear_context_scratch_floats(p.rows, p.in, t); });
    for (Mode mode : {Mode::kFast, Mode::kReference}) {
      for (int i = 0; i < 3; ++i) {
        std::vector<float> y(portable.size());
        kernels::linear(mode, p.x.data(), p.rows, p.in, w, p.out, p.bias.data(), y.data(), contexts[i]);
        ASSERT_TRUE(same_bits(portable, y)) << p.rows << "x" << p.in << "x" << p.out << " threads " << i + 1;
      }
    }
  }
}

// Against exact math: on the bf16-rounded inputs the f32 accumulation is as good as f32 (2e-6 of
// sum |x w|); on the original inputs the rounding of x and w to bf16 (2^-9 relative each) dominates.
TEST(KernelsThreaded, Bf16GemmAccuracyAgainstDouble) {
  const Problem p(19, 1000, 70);
  std::vector<uint16_t> packed(static_cast<size_t>(kernels::packed_bf16_linear_elements(p.out, p.in)));
  kernels::pack_bf16_linear_weights(p.w.data(), p.out, p.in, packed.data());
  kernels::LinearWeights w;
  w.bf16 = packed.data();
  std::vector<float> y(static_cast<size_t>(p.rows * p.out));
  kernels::linear(Mode::kFast, p.x.data(), p.rows, p.in, w, p.out, p.bias.data(), y.data());
  double worst_rounded = 0, worst_exact = 0;
  for (int64_t r = 0; r < p.rows; ++r) {
    for (int64_t o = 0; o < p.out; ++o) {
      double rounded = p.bias[static_cast<size_t>(o)], exact = rounded, magnitude = std::abs(rounded);
      for (int64_t k = 0; k < p.in; ++k) {
        const float xv = p.x[static_cast<size_t>(r * p.in + k)], wv = p.w[static_cast<size_t>(o * p.in + k)];
        rounded += static_cast<double>(bf16_to_f32(f32_to_bf16(xv))) * bf16_to_f32(f32_to_bf16(wv));
        exact += static_cast<double>(xv) * wv;
        magnitude += std::abs(static_cast<double>(xv) * wv);
      }
      const double got = y[static_cast<size_t>(r * p.out + o)];
      worst_rounded = std::max(worst_rounded, std::abs(got - rounded) / magnitude);
      worst_exact = std::max(worst_exact, std::abs(got - exact) / magnitude);
    }
  }
  EXPECT_LE(worst_rounded, 2e-6);
  EXPECT_LE(worst_exact, 1e-2);
  EXPECT_GT(worst_exact, 1e-5);  // bf16 rounding did happen
}

}  // namespace
}  // namespace loopvla
