// GEMM throughput of the runtime's linear kernels on the decoder's projections at a 256-token
// control step (Qwen3-VL-2B shapes, and the `small` synth model's), all measured in the same run
// so only ratios count (the machine is shared: DESIGN.md §7):
//   legacy  the single-threaded f32 kernel before issue 13 (bench/legacy_linear.cpp), the baseline
//   f32     kernels::linear with an execution context, 1 and 2 threads (same bits as legacy)
//   bf16    the bf16 GEMM (AVX512-BF16 where built, else portable), 1 and 2 threads
//   eigen   Eigen's single-threaded GEMM, for reference
// Prints GFLOP/s (median of the repetitions) and each ratio to legacy, then int8 / int4:g32
// weights kept quantized (dequantized per column tile) at 1 and 2 threads relative to f32 2T.
//   bench_gemm [REPEATS] [--quick]   (--quick: small shapes only)
#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "bench/legacy_linear.h"
#include "runtime/kernels.h"
#include "runtime/random.h"
#include "runtime/thread_pool.h"

namespace {

using namespace loopvla;
using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Shape {
  const char* name;
  int64_t rows, in, out;
  bool small;
};
constexpr Shape kShapes[] = {
    {"small.mlp_up", 256, 256, 1536, true}, {"small.down", 256, 768, 256, true}, {"2b.qkv", 256, 2048, 4096, false},
    {"2b.o", 256, 2048, 2048, false},       {"2b.gate_up", 256, 2048, 12288, false}, {"2b.down", 256, 6144, 2048, false},
};

std::vector<float> random_values(int64_t n, uint64_t seed) {
  SplitMix64 rng(seed);
  std::vector<float> v(static_cast<size_t>(n));
  for (float& x : v) x = rng.uniform_pm1();
  return v;
}

// Median seconds of `repeats` timed calls (after one warm-up).
template <typename F>
double median_seconds(F&& call, int repeats) {
  call();
  std::vector<double> times;
  for (int i = 0; i < repeats; ++i) {
    const auto start = std::chrono::steady_clock::now();
    call();
    times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

// A pool of each thread count and one scratch large enough for every shape.
struct Contexts {
  ThreadPool one{1}, two{2};
  std::vector<float> scratch;
  Contexts() {
    int64_t floats = 0;
    for (const Shape& s : kShapes) floats = std::max(floats, kernels::linear_context_scratch_floats(s.rows, s.in, 2));
    scratch.resize(static_cast<size_t>(floats));
  }
  kernels::ExecContext get(int threads) { return {threads == 1 ? &one : &two, scratch.data(), static_cast<int64_t>(scratch.size())}; }
};

struct Quantized {
  std::vector<uint8_t> codes;
  std::vector<float> scales;
  kernels::LinearWeights weights;
  Quantized(const Shape& s, int bits, int64_t group) {
    SplitMix64 rng(3);
    std::vector<uint8_t> payload(static_cast<size_t>(s.out * s.in * bits / 8));
    for (uint8_t& b : payload) b = static_cast<uint8_t>(rng.next());
    const std::vector<float> scale(static_cast<size_t>(s.out * s.in / group), 0.01f);
    codes.resize(static_cast<size_t>(kernels::quantized_panel_code_bytes(s.out, s.in, bits)));
    scales.resize(static_cast<size_t>(kernels::quantized_panel_scale_floats(s.out, s.in, group)));
    kernels::pack_quantized_linear(payload.data(), scale.data(), s.out, s.in, bits, group, codes.data(), scales.data());
    weights.quantized = {codes.data(), scales.data(), bits, group, nullptr};
  }
};

void bench_shape(const Shape& s, Contexts& contexts, int repeats) {
  const auto x = random_values(s.rows * s.in, 1), w = random_values(s.out * s.in, 2);
  std::vector<float> packed(static_cast<size_t>(kernels::packed_linear_floats(s.out, s.in))), y(static_cast<size_t>(s.rows * s.out)), y_legacy(y.size());
  std::vector<uint16_t> packed_bf16(static_cast<size_t>(kernels::packed_bf16_linear_elements(s.out, s.in)));
  kernels::pack_linear_weights(w.data(), s.out, s.in, packed.data());
  kernels::pack_bf16_linear_weights(w.data(), s.out, s.in, packed_bf16.data());
  const kernels::LinearWeights f32{w.data(), packed.data()};
  kernels::LinearWeights bf16;
  bf16.bf16 = packed_bf16.data();
  auto run = [&](const kernels::LinearWeights& weights, int threads) {
    return median_seconds([&] { kernels::linear(kernels::Mode::kFast, x.data(), s.rows, s.in, weights, s.out, nullptr, y.data(), contexts.get(threads)); }, repeats);
  };
  const double legacy = median_seconds([&] { legacy::linear_packed(x.data(), s.rows, s.in, packed.data(), s.out, nullptr, y_legacy.data()); }, repeats);
  const double f32_1 = run(f32, 1), f32_2 = run(f32, 2);
  const bool same = std::memcmp(y.data(), y_legacy.data(), y.size() * sizeof(float)) == 0;
  const double bf16_1 = run(bf16, 1), bf16_2 = run(bf16, 2);
  const Eigen::Map<const RowMatrix> X(x.data(), s.rows, s.in), W(w.data(), s.out, s.in);
  Eigen::Map<RowMatrix> Y(y.data(), s.rows, s.out);
  const double eigen = median_seconds([&] { Y.noalias() = X * W.transpose(); }, repeats);
  const double gflop = 2.0 * static_cast<double>(s.rows * s.in * s.out) / 1e9;
  std::printf("%-13s %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f | %5.2fx %5.2fx %5.2fx %5.2fx  %s\n", s.name, gflop / legacy, gflop / f32_1, gflop / f32_2,
              gflop / bf16_1, gflop / bf16_2, gflop / eigen, legacy / f32_1, legacy / f32_2, legacy / bf16_1, legacy / bf16_2,
              same ? "f32 bits = legacy" : "F32 BITS DIFFER FROM LEGACY");
  const Quantized int8(s, 8, s.in), int4(s, 4, 32);
  std::printf("%-13s int8 1T %.2fx 2T %.2fx, int4:g32 1T %.2fx 2T %.2fx  (time relative to f32 2T)\n", "", run(int8.weights, 1) / f32_2,
              run(int8.weights, 2) / f32_2, run(int4.weights, 1) / f32_2, run(int4.weights, 2) / f32_2);
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 7;
  bool quick = false;
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--quick") quick = true;
    else repeats = std::atoi(argv[i]);
  }
  Contexts contexts;
  std::printf("bf16 path: %s; M = 256; GFLOP/s (median of %d), then throughput ratios to legacy (1 thread)\n",
              kernels::bf16_gemm_uses_avx512() ? "AVX512-BF16" : "portable", repeats);
  std::printf("%-13s %6s %6s %6s %6s %6s %6s | %6s %6s %6s %6s\n", "shape", "legacy", "f32-1T", "f32-2T", "bf16-1", "bf16-2", "eigen", "f32-1T", "f32-2T",
              "bf16-1", "bf16-2");
  for (const Shape& s : kShapes) {
    if (!quick || s.small) bench_shape(s, contexts, repeats);
  }
  return 0;
}
