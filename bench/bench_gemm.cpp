// GEMM throughput of the fast linear kernel (packed weights, allocation-free) against Eigen's
// blocked GEMM on the same shapes, single-threaded, measured in the same process: the decoder's
// projections at a 256-token control step for the `small` synth model and for Qwen3-VL-2B.
// Prints GFLOP/s of each and the ratio ours / Eigen (median of the repetitions), then the same
// kernel on weights kept quantized (int8, int4:g32 panels, dequantized a block at a time) with
// their time relative to the f32 panels and the weight bytes they keep resident.
//   bench_gemm [REPEATS]
#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "runtime/kernels.h"
#include "runtime/random.h"

namespace {

using namespace loopvla;
using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Shape {
  const char* name;
  int64_t rows, in, out;
};
constexpr Shape kShapes[] = {
    {"small.mlp_up", 256, 256, 1536},
    {"small.down", 256, 768, 256},
    {"2b.qkv", 256, 2048, 4096},
    {"2b.down", 256, 6144, 2048},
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

// Seconds of the fast linear on weights kept quantized (random codes, scales 0.01).
double quantized_seconds(const Shape& s, const std::vector<float>& x, int bits, int64_t group, std::vector<float>& y, int repeats) {
  SplitMix64 rng(3);
  std::vector<uint8_t> payload(static_cast<size_t>(s.out * s.in * bits / 8));
  for (uint8_t& b : payload) b = static_cast<uint8_t>(rng.next());
  const std::vector<float> scale(static_cast<size_t>(s.out * s.in / group), 0.01f);
  std::vector<uint8_t> codes(static_cast<size_t>(kernels::quantized_panel_code_bytes(s.out, s.in, bits)));
  std::vector<float> scales(static_cast<size_t>(kernels::quantized_panel_scale_floats(s.out, s.in, group)));
  std::vector<float> panel_scratch(static_cast<size_t>(kernels::quantized_panel_scratch_floats(s.in)));
  kernels::pack_quantized_linear(payload.data(), scale.data(), s.out, s.in, bits, group, codes.data(), scales.data());
  kernels::LinearWeights w;
  w.quantized = {codes.data(), scales.data(), bits, group, panel_scratch.data()};
  return median_seconds([&] { kernels::linear(kernels::Mode::kFast, x.data(), s.rows, s.in, w, s.out, nullptr, y.data()); }, repeats);
}

}  // namespace

int main(int argc, char** argv) {
  const int repeats = argc > 1 ? std::atoi(argv[1]) : 7;
  std::printf("%-14s %10s %10s %8s\n", "shape", "ours", "eigen", "ratio");
  for (const Shape& s : kShapes) {
    const auto x = random_values(s.rows * s.in, 1), w = random_values(s.out * s.in, 2);
    std::vector<float> packed(static_cast<size_t>(kernels::packed_linear_floats(s.out, s.in))), y(static_cast<size_t>(s.rows * s.out));
    kernels::pack_linear_weights(w.data(), s.out, s.in, packed.data());
    const double ours = median_seconds([&] { kernels::linear(kernels::Mode::kFast, x.data(), s.rows, s.in, {w.data(), packed.data()}, s.out, nullptr, y.data()); }, repeats);
    const Eigen::Map<const RowMatrix> X(x.data(), s.rows, s.in), W(w.data(), s.out, s.in);
    Eigen::Map<RowMatrix> Y(y.data(), s.rows, s.out);
    const double eigen = median_seconds([&] { Y.noalias() = X * W.transpose(); }, repeats);
    const double gflop = 2.0 * static_cast<double>(s.rows * s.in * s.out) / 1e9;
    std::printf("%-14s %7.1f GF %7.1f GF %7.2fx  (GFLOP/s, single thread; ratio = ours / eigen throughput)\n", s.name, gflop / ours, gflop / eigen,
                eigen / ours);
    const double int8 = quantized_seconds(s, x, 8, s.in, y, repeats), int4 = quantized_seconds(s, x, 4, 32, y, repeats);
    const double f32_mb = static_cast<double>(s.out * s.in) * 4 / 1e6;
    std::printf("%-14s   int8 %.2fx time of f32 panels (%.1f MB resident vs %.1f)   int4:g32 %.2fx (%.1f MB)\n", "", int8 / ours,
                f32_mb / 4 + static_cast<double>(s.out) * 4 / 1e6, f32_mb, int4 / ours, f32_mb / 8 + f32_mb / 32);
  }
  return 0;
}
