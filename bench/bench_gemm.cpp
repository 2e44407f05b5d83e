// GEMM throughput of the runtime's linear kernels on the decoder's projections at a 256-token
// control step (Qwen3-VL-2B shapes, its vision tower's, and the `small` synth model's), on every ISA path this CPU
// supports (kernels::set_isa), all measured in the same run so only ratios count (the machine is
// shared: DESIGN.md §7):
//   f32   the blocked f32 GEMM (packed f32 weights)
//   bf16  the bf16 GEMM (VDPBF16PS on avx512bf16, the portable bit-identical code elsewhere)
//   int8  the int8 x int8 GEMM (per-row dynamic u8 activations; VPDPBUSD on avx512bf16)
//   int4  the same with int4:g32 weights unpacked to s8 per column tile
// Prints GFLOP/s (median of the repetitions, nominal 2*M*K*N flops) and the throughput ratios
// int8/bf16, int8/f32, bf16/f32 of the same path in the same run.
//   bench_gemm [REPEATS] [--quick] [--threads N] [--isa NAME] [--rows M]... [--layer S [--precision f32|bf16]]
//   (--quick: small shapes only; default 2 threads, every supported path, M = 256; each --rows
//   adds a sequence length M, measured in turn: 64 and 1024 bracket the control steps; --layer S:
//   the 2B layer's four GEMMs in a row at S rows, REPEATS timed runs, JSON lines for peers.sh;
//   --precision: that one only)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "runtime/error.h"
#include "runtime/kernels.h"
#include "runtime/random.h"
#include "runtime/thread_pool.h"

namespace {

using namespace loopvla;

// kDecoder: the 2B decoder layer's four GEMMs (--layer times them); kVision: the 2B vision
// tower's (hidden 1024, MLP 4096), whose M is its patch count (512 for two 256x256 views).
enum class Group { kSmall, kDecoder, kVision };
struct Shape {
  const char* name;
  int64_t in, out;
  Group group;
};
constexpr Shape kShapes[] = {
    {"small.mlp_up", 256, 1536, Group::kSmall},   {"small.down", 768, 256, Group::kSmall},    {"2b.qkv", 2048, 4096, Group::kDecoder},
    {"2b.o", 2048, 2048, Group::kDecoder},        {"2b.gate_up", 2048, 12288, Group::kDecoder}, {"2b.down", 6144, 2048, Group::kDecoder},
    {"vit.qkv", 1024, 3072, Group::kVision},      {"vit.o", 1024, 1024, Group::kVision},      {"vit.fc1", 1024, 4096, Group::kVision},
    {"vit.fc2", 4096, 1024, Group::kVision},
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

// The four weight forms of one shape, packed once, and `rows` rows of x.
struct Operands {
  std::vector<float> x, packed, y;
  std::vector<uint16_t> packed_bf16;
  kernels::LinearWeights f32, bf16;
  Quantized int8, int4;
  Operands(const Shape& s, int64_t rows)
      : x(random_values(rows * s.in, 1)), packed(static_cast<size_t>(kernels::packed_linear_floats(s.out, s.in))),
        y(static_cast<size_t>(rows * s.out)), packed_bf16(static_cast<size_t>(kernels::packed_bf16_linear_elements(s.out, s.in))),
        int8(s, 8, s.in), int4(s, 4, 32) {
    const auto w = random_values(s.out * s.in, 2);
    kernels::pack_linear_weights(w.data(), s.out, s.in, packed.data());
    kernels::pack_bf16_linear_weights(w.data(), s.out, s.in, packed_bf16.data());
    f32.packed = packed.data();
    bf16.bf16 = packed_bf16.data();
  }
};

void bench_shape(const Shape& s, int64_t rows, const kernels::ExecContext& context, int repeats) {
  Operands o(s, rows);
  auto gflops = [&](const kernels::LinearWeights& weights) {
    const double seconds =
        median_seconds([&] { kernels::linear(kernels::Mode::kFast, o.x.data(), rows, s.in, weights, s.out, nullptr, o.y.data(), context); }, repeats);
    return 2.0 * static_cast<double>(rows * s.in * s.out) / 1e9 / seconds;
  };
  const double f32 = gflops(o.f32), bf16 = gflops(o.bf16), int8 = gflops(o.int8.weights), int4 = gflops(o.int4.weights);
  std::printf("  %-13s %7.1f %7.1f %7.1f %7.1f | %6.2fx %6.2fx %6.2fx\n", s.name, f32, bf16, int8, int4, int8 / bf16, int8 / f32, bf16 / f32);
}

// --layer S: the 2B layer's four GEMMs (qkv, o, gate_up, down) at S rows timed in a row, as
// bench/peers.sh's oneDNN runner times its own (all four weight sets resident, so each call's
// weights come from memory as in a layer): one JSON line per precision, in that runner's fields.
void bench_layer_gemms(int64_t rows, const std::string& only, const kernels::ExecContext& context, int runs, int threads) {
  std::vector<std::unique_ptr<Operands>> gemms;
  std::vector<const Shape*> shapes;
  for (const Shape& s : kShapes) {
    if (s.group != Group::kDecoder) continue;
    gemms.push_back(std::make_unique<Operands>(s, rows));
    shapes.push_back(&s);
  }
  const std::pair<const char*, kernels::LinearWeights Operands::*> precisions[] = {{"f32", &Operands::f32}, {"bf16", &Operands::bf16}};
  for (const auto& [name, weights] : precisions) {
    if (!only.empty() && only != name) continue;
    std::vector<double> ms;
    for (int i = 0; i < 1 + runs; ++i) {  // one warm-up
      const auto start = std::chrono::steady_clock::now();
      for (size_t g = 0; g < gemms.size(); ++g) {
        Operands& o = *gemms[g];
        kernels::linear(kernels::Mode::kFast, o.x.data(), rows, shapes[g]->in, o.*weights, shapes[g]->out, nullptr, o.y.data(), context);
      }
      if (i > 0) ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    }
    std::vector<double> sorted = ms;
    std::sort(sorted.begin(), sorted.end());
    std::printf("{\"precision\": \"%s\", \"ms\": %.3f, \"runs_ms\": [", name, sorted[(sorted.size() - 1) / 2]);
    for (size_t i = 0; i < ms.size(); ++i) std::printf("%s%.3f", i ? ", " : "", ms[i]);
    std::printf("], \"threads\": %d}\n", threads);
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // each shape's line as it is measured
  int repeats = 7, threads = 2;
  bool quick = false;
  std::vector<kernels::Isa> paths;
  std::vector<int64_t> row_counts;
  int64_t layer_rows = 0;
  std::string layer_precision;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--quick") {
        quick = true;
      } else if (a == "--threads" && i + 1 < argc) {
        threads = std::atoi(argv[++i]);
      } else if (a == "--rows" && i + 1 < argc) {
        row_counts.push_back(std::max(1, std::atoi(argv[++i])));
      } else if (a == "--layer" && i + 1 < argc) {
        layer_rows = std::max(1, std::atoi(argv[++i]));
      } else if (a == "--precision" && i + 1 < argc) {
        layer_precision = argv[++i];
      } else if (a == "--isa" && i + 1 < argc) {
        paths.push_back(kernels::parse_isa(argv[++i]));
      } else {
        repeats = std::max(1, std::atoi(argv[i]));
      }
    }
    if (layer_rows > 0) row_counts = {layer_rows};
    if (row_counts.empty()) row_counts.push_back(256);
    const kernels::Isa layer_isa = paths.empty() ? kernels::best_isa() : paths.front();  // --layer: one path
    if (paths.empty()) {
      for (kernels::Isa isa : kernels::kAllIsas) {
        if (kernels::isa_supported(isa)) paths.push_back(isa);
      }
    }
    ThreadPool pool(threads);
    int64_t floats = 0;
    const int64_t most_rows = *std::max_element(row_counts.begin(), row_counts.end());
    for (const Shape& s : kShapes) floats = std::max(floats, kernels::linear_context_scratch_floats(most_rows, s.in, pool.size()));
    std::vector<float> scratch(static_cast<size_t>(floats));
    const kernels::ExecContext context{&pool, scratch.data(), floats};
    if (layer_rows > 0) {
      kernels::set_isa(layer_isa);
      bench_layer_gemms(layer_rows, layer_precision, context, repeats, pool.size());
      return 0;
    }
    std::printf("%d thread(s); GFLOP/s (median of %d), then throughput ratios in the same run\n", pool.size(), repeats);
    for (kernels::Isa isa : paths) {
      kernels::set_isa(isa);
      std::printf("path %s (bf16 GEMM on %s)\n", kernels::isa_name(isa), kernels::bf16_gemm_uses_avx512() ? "AVX512-BF16" : "portable code");
      for (const int64_t rows : row_counts) {
        std::printf("  M = %-9lld %7s %7s %7s %7s | %7s %7s %7s\n", static_cast<long long>(rows), "f32", "bf16", "int8", "int4g32", "i8/bf16",
                    "i8/f32", "bf16/f32");
        for (const Shape& s : kShapes) {
          if (!quick || s.group == Group::kSmall) bench_shape(s, rows, context, repeats);
        }
      }
    }
  } catch (const InputError& e) {
    std::fprintf(stderr, "bench_gemm: %s\n", e.what());
    return 2;
  }
  return 0;
}
