// Run-time ISA dispatch (runtime/kernels/isa.cpp): every path the CPU supports, set in-process
// with kernels::set_isa and through LOOPVLA_ISA in the CLI.
//   - f32 GEMM and attention: each path within the fast-vs-reference tolerance (2e-6 relative to
//     the largest output); the FMA paths (avx2, avx512, avx512bf16) bit-identical to each other,
//     since every output is the same fused multiply-add chain whatever the vector width;
//   - bf16 GEMM: the same bits on every path (VDPBF16PS or the portable emulation);
//   - names: unknown values and paths the CPU lacks are named errors; the CLI exits 2.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <vector>

#include "runtime/dtype.h"
#include "runtime/error.h"
#include "runtime/kernels.h"
#include "runtime/kernels/internal.h"
#include "runtime/random.h"
#include "runtime/thread_pool.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

using test::random_values;
using test::same_bits;

using kernels::Isa;
using kernels::Mode;

double max_relative_to_scale(const std::vector<float>& a, const std::vector<float>& b) {
  double scale = 1e-30, worst = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    scale = std::max(scale, static_cast<double>(std::abs(b[i])));
    worst = std::max(worst, static_cast<double>(std::abs(a[i] - b[i])));
  }
  return worst / scale;
}

std::vector<Isa> supported_paths() {
  std::vector<Isa> out;
  for (Isa isa : kernels::kAllIsas) {
    if (kernels::isa_supported(isa)) out.push_back(isa);
  }
  return out;
}

bool has_fma(Isa isa) { return isa != Isa::kPortable; }

// Restores the best path when a test ends, whatever it set.
struct RestoreIsa {
  ~RestoreIsa() { kernels::set_isa(kernels::best_isa()); }
};

TEST(KernelsIsa, EverySupportedPathRunsTheF32GemmAndFmaPathsAgreeBitForBit) {
  const RestoreIsa restore;
  std::printf("paths: ");
  for (Isa isa : supported_paths()) std::printf("%s ", kernels::isa_name(isa));
  std::printf("(best %s)\n", kernels::isa_name(kernels::best_isa()));
  ThreadPool pool(2);
  for (const auto& s : std::vector<std::vector<int64_t>>{{37, 1100, 97}, {6, 512, 64}, {13, 77, 33}}) {
    const int64_t rows = s[0], in = s[1], out = s[2];
    const auto x = random_values(static_cast<size_t>(rows * in), 1), w = random_values(static_cast<size_t>(out * in), 2, 0.1f);
    const auto bias = random_values(static_cast<size_t>(out), 3);
    std::vector<float> packed(static_cast<size_t>(kernels::packed_linear_floats(out, in)));
    kernels::pack_linear_weights(w.data(), out, in, packed.data());
    const kernels::LinearWeights weights{w.data(), packed.data()};
    std::vector<float> ref(static_cast<size_t>(rows * out)), fma_bits;
    kernels::linear(Mode::kReference, x.data(), rows, in, weights, out, bias.data(), ref.data());
    std::vector<float> scratch(static_cast<size_t>(kernels::linear_context_scratch_floats(rows, in, 2)));
    for (Isa isa : supported_paths()) {
      kernels::set_isa(isa);
      ASSERT_EQ(kernels::active_isa(), isa);
      std::vector<float> single(ref.size()), threaded(ref.size());
      kernels::linear(Mode::kFast, x.data(), rows, in, weights, out, bias.data(), single.data());
      kernels::linear(Mode::kFast, x.data(), rows, in, weights, out, bias.data(), threaded.data(),
                      {&pool, scratch.data(), static_cast<int64_t>(scratch.size())});
      EXPECT_LE(max_relative_to_scale(single, ref), 2e-6) << kernels::isa_name(isa);
      EXPECT_TRUE(same_bits(single, threaded)) << kernels::isa_name(isa);
      if (!has_fma(isa)) continue;
      if (fma_bits.empty()) fma_bits = single;
      EXPECT_TRUE(same_bits(fma_bits, single)) << kernels::isa_name(isa) << " " << rows << "x" << in << "x" << out;
    }
  }
}

// BF16 weights kept as bf16 in the f32 GEMM's layout must give, on every path, single-threaded and
// threaded, and in the reference, the bits of the same GEMM over their values widened to f32.
TEST(KernelsIsa, Bf16ValuesInTheF32GemmGiveTheBitsOfTheirF32Values) {
  const RestoreIsa restore;
  ThreadPool pool(2);
  for (const auto& s : std::vector<std::vector<int64_t>>{{37, 1100, 97}, {6, 512, 64}, {13, 77, 33}}) {
    const int64_t rows = s[0], in = s[1], out = s[2];
    const auto x = random_values(static_cast<size_t>(rows * in), 1), w = random_values(static_cast<size_t>(out * in), 2, 0.1f);
    const auto bias = random_values(static_cast<size_t>(out), 3);
    std::vector<uint16_t> bits(w.size());
    std::vector<float> widened(w.size());
    for (size_t i = 0; i < w.size(); ++i) {
      bits[i] = f32_to_bf16(w[i]);
      widened[i] = bf16_to_f32(bits[i]);
    }
    std::vector<float> packed(static_cast<size_t>(kernels::packed_linear_floats(out, in)));
    kernels::pack_linear_weights(widened.data(), out, in, packed.data());
    std::vector<uint16_t> packed_bits(static_cast<size_t>(kernels::packed_bf16_linear_elements(out, in)));
    // Packed panel by panel (as the interpreter packs from the file) and whole alike.
    for (int64_t first = 0; first < out; first += kernels::kLinearPanel) {
      kernels::pack_bf16_linear_weights(bits.data() + first * in, std::min(kernels::kLinearPanel, out - first), in,
                                        packed_bits.data() + kernels::packed_bf16_linear_elements(first, in));
    }
    std::vector<uint16_t> whole(packed_bits.size());
    kernels::pack_bf16_linear_weights(bits.data(), out, in, whole.data());
    EXPECT_EQ(whole, packed_bits);
    const kernels::LinearWeights f32_weights{widened.data(), packed.data()};
    kernels::LinearWeights bf16_weights;
    bf16_weights.packed_bf16_values = packed_bits.data();
    std::vector<float> scratch(static_cast<size_t>(kernels::linear_context_scratch_floats(rows, in, 2)));
    const kernels::ExecContext context{&pool, scratch.data(), static_cast<int64_t>(scratch.size())};
    std::vector<float> want(static_cast<size_t>(rows * out)), got(want.size());
    kernels::linear(Mode::kReference, x.data(), rows, in, f32_weights, out, bias.data(), want.data());
    kernels::linear(Mode::kReference, x.data(), rows, in, bf16_weights, out, bias.data(), got.data());
    EXPECT_TRUE(same_bits(want, got)) << "reference " << rows << "x" << in << "x" << out;
    for (Isa isa : supported_paths()) {
      kernels::set_isa(isa);
      kernels::linear(Mode::kFast, x.data(), rows, in, f32_weights, out, bias.data(), want.data());
      kernels::linear(Mode::kFast, x.data(), rows, in, bf16_weights, out, bias.data(), got.data());
      EXPECT_TRUE(same_bits(want, got)) << kernels::isa_name(isa) << " " << rows << "x" << in << "x" << out;
      kernels::linear(Mode::kFast, x.data(), rows, in, f32_weights, out, bias.data(), want.data(), context);
      kernels::linear(Mode::kFast, x.data(), rows, in, bf16_weights, out, bias.data(), got.data(), context);
      EXPECT_TRUE(same_bits(want, got)) << kernels::isa_name(isa) << " threaded " << rows << "x" << in << "x" << out;
    }
  }
}

// The paths block queries and keys differently (8 or 6 queries per score and value tile, value
// tiles of 3 or 2 vectors, a scalar fallback where v_dim is not a whole number of vectors): every case must give
// the FMA paths the same bits. Lengths past one query block and one key block, none a multiple.
TEST(KernelsIsa, AttentionOnEveryPathAndFmaPathsAgreeBitForBit) {
  const RestoreIsa restore;
  const int64_t q_heads = 4, kv_heads = 2;
  struct Case {
    kernels::MaskKind mask;
    int64_t q_len, kv_len, head_dim, v_dim;
  };
  const Case cases[] = {{kernels::MaskKind::kCausal, 45, 45, 8, 8},     {kernels::MaskKind::kCausal, 45, 45, 64, 64},
                        {kernels::MaskKind::kCausal, 70, 70, 128, 136}, {kernels::MaskKind::kStructured, 41, 41, 64, 40},
                        {kernels::MaskKind::kNone, 13, 37, 32, 48}};
  for (const Case& c : cases) {
    const auto q = random_values(static_cast<size_t>(c.q_len * q_heads * c.head_dim), 4, 2.0f);
    const auto k = random_values(static_cast<size_t>(c.kv_len * kv_heads * c.head_dim), 5, 2.0f);
    const auto v = random_values(static_cast<size_t>(c.kv_len * kv_heads * c.v_dim), 6);
    std::vector<int64_t> types(static_cast<size_t>(c.kv_len), 0);
    for (size_t i = types.size() - 9; i < types.size(); ++i) types[i] = i + 2 < types.size() ? kernels::kActionToken : kernels::kSufficiencyToken;
    const kernels::AttentionMask mask{c.mask, c.mask == kernels::MaskKind::kStructured ? types.data() : nullptr, true};
    const float scale = 1.0f / std::sqrt(static_cast<float>(c.head_dim));
    const std::string name = "q_len " + std::to_string(c.q_len) + " head_dim " + std::to_string(c.head_dim) + " v_dim " + std::to_string(c.v_dim);
    std::vector<float> ref(static_cast<size_t>(c.q_len * q_heads * c.v_dim)), fma_bits;
    kernels::attention(Mode::kReference, q.data(), k.data(), v.data(), c.q_len, c.kv_len, q_heads, kv_heads, c.head_dim, c.v_dim, scale, mask,
                       ref.data(), nullptr);
    std::vector<float> scratch(static_cast<size_t>(kernels::attention_scratch_floats(c.kv_len, c.head_dim)));
    for (Isa isa : supported_paths()) {
      kernels::set_isa(isa);
      std::vector<float> got(ref.size());
      kernels::attention(Mode::kFast, q.data(), k.data(), v.data(), c.q_len, c.kv_len, q_heads, kv_heads, c.head_dim, c.v_dim, scale, mask,
                         got.data(), scratch.data());
      EXPECT_LE(max_relative_to_scale(got, ref), 2e-6) << kernels::isa_name(isa) << " " << name;
      if (!has_fma(isa)) continue;
      if (fma_bits.empty()) fma_bits = got;
      EXPECT_TRUE(same_bits(fma_bits, got)) << kernels::isa_name(isa) << " " << name;
    }
  }
}

// An activation on every path against its double-precision reference: within `ulps(x)` float
// ulps (or 1e-36 absolute where the value is that small), an element's bits the same whatever n
// (the vector body and the scalar tail), and every FMA path the same bits.
using Activation = void (*)(const float*, float*, int64_t);
void expect_activation_on_every_path(Activation fast, Activation reference, std::vector<float> x, double (*ulps)(double), const char* name) {
  const RestoreIsa restore;
  for (float edge : {0.0f, -0.0f, 1e-30f, -1e-30f, 30.0f, -30.0f, 87.5f, -87.5f, 100.0f, -100.0f}) x.push_back(edge);
  std::vector<float> ref(x.size()), fma_bits;
  reference(x.data(), ref.data(), static_cast<int64_t>(x.size()));
  for (Isa isa : supported_paths()) {
    kernels::set_isa(isa);
    std::vector<float> got(x.size()), one(x.size());
    fast(x.data(), got.data(), static_cast<int64_t>(x.size()));
    for (size_t i = 0; i < x.size(); ++i) {
      EXPECT_LE(std::fabs(got[i] - ref[i]), ulps(x[i]) * std::numeric_limits<float>::epsilon() * std::fabs(ref[i]) + 1e-36)
          << name << " " << kernels::isa_name(isa) << " x " << x[i] << " got " << got[i] << " want " << ref[i];
    }
    for (size_t i = 0; i < x.size(); ++i) fast(&x[i], &one[i], 1);
    EXPECT_TRUE(same_bits(got, one)) << name << " " << kernels::isa_name(isa) << ": one element at a time";
    if (!has_fma(isa)) continue;
    if (fma_bits.empty()) fma_bits = got;
    EXPECT_TRUE(same_bits(fma_bits, got)) << name << " " << kernels::isa_name(isa);
  }
}

// silu's exponential is the paths' own: within 4 ulps (below x = -88, where e^-x is clamped,
// within 1e-36 of a value that small).
TEST(KernelsIsa, SiluIsCloseToDoublePrecisionAndTheSameBitsOnEveryFmaPath) {
  expect_activation_on_every_path(kernels::silu, kernels::reference::silu, random_values(4099, 9, 30.0f), [](double) { return 4.0; }, "silu");
}

// gelu_tanh as x / (1 + e^-2u): within (8 + 4 |2u|) ulps, since 2u itself is computed in float and
// e^-2u turns its relative rounding into |2u| times as many ulps of the (tiny) result for very
// negative x.
TEST(KernelsIsa, GeluTanhIsCloseToDoublePrecisionAndTheSameBitsOnEveryFmaPath) {
  expect_activation_on_every_path(
      kernels::gelu_tanh, kernels::reference::gelu_tanh, random_values(4099, 10, 12.0f),
      [](double v) { return 8.0 + 4.0 * std::fabs(1.5957691216057308 * (v + 0.044715 * v * v * v)); }, "gelu_tanh");
}

// gelu (erf form) through erfc's fit: its 1.2e-7 fractional error (2 ulps), the exponential's few,
// and for negative x the exponent -z^2 + P(t) carried into e^(...): z = -x / sqrt 2's rounding
// moves z^2 by z^2 eps (x^2 / 2 ulps of the result), the exponent's own rounding to float adds up
// to half an ulp of z^2 (x^2 / 4), and without FMA so does z^2's: within 16 + x^2 ulps (the
// inputs stay above -13; below, the clamped exponential leaves values under 2e-38, which the
// helper's 1e-36 absolute slack covers at the -30 and -100 edges).
TEST(KernelsIsa, GeluIsCloseToDoublePrecisionAndTheSameBitsOnEveryFmaPath) {
  expect_activation_on_every_path(kernels::gelu, kernels::reference::gelu, random_values(4099, 11, 12.0f), [](double v) { return 16.0 + v * v; },
                                  "gelu");
}

TEST(KernelsIsa, Bf16GemmIsTheSameBitsOnEveryPath) {
  const RestoreIsa restore;
  const int64_t rows = 19, in = 301, out = 70;
  const auto x = random_values(static_cast<size_t>(rows * in), 7), w = random_values(static_cast<size_t>(out * in), 8, 0.1f);
  std::vector<uint16_t> packed(static_cast<size_t>(kernels::packed_bf16_linear_elements(out, in)));
  kernels::pack_bf16_linear_weights(w.data(), out, in, packed.data());
  kernels::LinearWeights weights;
  weights.bf16 = packed.data();
  ThreadPool pool(3);
  std::vector<float> scratch(static_cast<size_t>(kernels::linear_context_scratch_floats(rows, in, 3))), want(static_cast<size_t>(rows * out));
  kernels::linear(Mode::kReference, x.data(), rows, in, weights, out, nullptr, want.data());
  for (Isa isa : supported_paths()) {
    kernels::set_isa(isa);
    std::vector<float> got(want.size());
    kernels::linear(Mode::kFast, x.data(), rows, in, weights, out, nullptr, got.data(), {&pool, scratch.data(), static_cast<int64_t>(scratch.size())});
    EXPECT_TRUE(same_bits(want, got)) << kernels::isa_name(isa) << (kernels::bf16_gemm_uses_avx512() ? " (AVX512-BF16)" : " (portable)");
  }
}

TEST(KernelsIsa, NamesRoundTripAndBadNamesAreNamedErrors) {
  for (Isa isa : kernels::kAllIsas) EXPECT_EQ(kernels::parse_isa(kernels::isa_name(isa)), isa);
  try {
    kernels::parse_isa("avx9000");
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("avx9000"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("avx512bf16"), std::string::npos) << e.what();
  }
  EXPECT_TRUE(kernels::isa_supported(Isa::kPortable));
  for (Isa isa : kernels::kAllIsas) {
    if (kernels::isa_supported(isa)) continue;
    EXPECT_THROW(kernels::set_isa(isa), InputError) << kernels::isa_name(isa);
  }
}

std::string file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The same model and tokens through the CLI under LOOPVLA_ISA=each path: the FMA paths write the
// same file byte for byte, for an f32 model and an int8 one (whose other ops are f32, so the
// portable path differs there; its int8 GEMM itself is path-independent: kernels_int8_test.cpp);
// an unknown value is a named error with exit code 2 and no output file.
TEST(KernelsIsa, LoopvlaIsaEnvironmentVariableSelectsThePath) {
  const test::ScratchDir dir;
  const std::string model = test::data_path("hf-tiny/qwen3"), int8 = dir.file("int8.safetensors"), loop = dir.file("loop.safetensors");
  for (const std::string& command : {"convert " + model + " -o " + loop + " --no-heads --anchor-layers 1 --loop-layers 1 --iterations 2",
                                     "optimize " + loop + " -o " + int8 + " --quantize int8"}) {
    const auto r = test::run_cli(command);
    ASSERT_EQ(r.exit_code, 0) << command << "\n" << r.output;
  }
  for (const std::string& input : {model, int8}) {
    std::string fma_bytes;
    for (Isa isa : supported_paths()) {
      const std::string out = dir.file(std::string("out.") + kernels::isa_name(isa) + ".safetensors");
      const auto r = test::run_command(std::string("LOOPVLA_ISA=") + kernels::isa_name(isa) + " " + LOOPVLA_CLI + " run " + input +
                                       " --tokens 1,2,3,4,5 -o " + out);
      ASSERT_EQ(r.exit_code, 0) << r.output;
      const std::string bytes = file_bytes(out);
      ASSERT_FALSE(bytes.empty());
      if (!has_fma(isa)) continue;
      if (fma_bytes.empty()) fma_bytes = bytes;
      EXPECT_EQ(bytes, fma_bytes) << input << " on " << kernels::isa_name(isa);
    }
  }
  const std::string never = dir.file("never.safetensors");
  const auto r = test::run_command(std::string("LOOPVLA_ISA=sse9 ") + LOOPVLA_CLI + " run " + model + " --tokens 1,2,3 -o " + never);
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("LOOPVLA_ISA"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("sse9"), std::string::npos) << r.output;
  EXPECT_FALSE(std::ifstream(never).good());
}

}  // namespace
}  // namespace loopvla
