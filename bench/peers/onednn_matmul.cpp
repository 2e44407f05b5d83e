// oneDNN's own matmul on the GEMMs of one Qwen3-VL-2B decoder layer (bench/peers.sh): for each
// precision, x[S,K] * W[K,N] for qkv (N 4096), o (2048), gate_up (12288) and down (K 6144, N 2048),
// weights reordered once into the primitive's preferred layout outside the timed loop, f32
// output. One timed run is the four GEMMs in a row; prints one JSON line per precision with the
// median and every run's milliseconds. Threads: oneDNN's CPU runtime (OMP_NUM_THREADS).
//   onednn_matmul S RUNS WARMUP [f32|bf16 ...]
// Built by bench/peers.sh (g++ ... -ldnnl) only where Debian's libdnnl-dev is installed.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "dnnl.hpp"

namespace {

using dnnl::memory;
using tag = memory::format_tag;
using dt = memory::data_type;

struct Gemm {
  const char* name;
  memory::dim k, n;
};
constexpr Gemm kGemms[] = {{"qkv", 2048, 4096}, {"o", 2048, 2048}, {"gate_up", 2048, 12288}, {"down", 6144, 2048}};

// Fills a memory object of f32 or bf16 with values in [-a, a] (bf16 by truncating f32 bits).
void fill(memory& m, dt type, size_t count, float a, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(-a, a);
  if (type == dt::f32) {
    float* p = static_cast<float*>(m.get_data_handle());
    for (size_t i = 0; i < count; ++i) p[i] = u(rng);
  } else {
    uint16_t* p = static_cast<uint16_t*>(m.get_data_handle());
    for (size_t i = 0; i < count; ++i) {
      const float f = u(rng);
      uint32_t bits;
      std::memcpy(&bits, &f, 4);
      p[i] = static_cast<uint16_t>(bits >> 16);
    }
  }
}

struct Prepared {
  dnnl::matmul prim;
  memory src, weights, dst;
};

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: onednn_matmul S RUNS WARMUP [f32|bf16 ...]\n");
    return 2;
  }
  const memory::dim s = std::atoll(argv[1]);
  const int runs = std::atoi(argv[2]), warmup = std::atoi(argv[3]);
  std::vector<std::string> precisions;
  for (int i = 4; i < argc; ++i) precisions.emplace_back(argv[i]);
  if (precisions.empty()) precisions = {"f32", "bf16"};

  dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  dnnl::stream stream(engine);
  std::mt19937 rng(7);
  for (const std::string& p : precisions) {
    const dt in = p == "bf16" ? dt::bf16 : dt::f32;
    std::vector<Prepared> gemms;
    for (const Gemm& g : kGemms) {
      const memory::desc src_md({s, g.k}, in, tag::ab);
      const memory::desc any_w({g.k, g.n}, in, tag::any);
      const memory::desc dst_md({s, g.n}, dt::f32, tag::ab);
      const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(src_md, any_w, dst_md), engine);
      // The weights as a user holds them (W^T of a [N,K] row-major linear: [K,N] with strides
      // (1, K)), reordered once into the layout the primitive prefers.
      const memory::desc user_w({g.k, g.n}, in, tag::ba);
      memory user(user_w, engine);
      fill(user, in, static_cast<size_t>(g.k * g.n), 0.02f, rng);
      memory packed(pd.weights_desc(), engine);
      dnnl::reorder(user, packed).execute(stream, user, packed);
      memory src(src_md, engine);
      fill(src, in, static_cast<size_t>(s * g.k), 1.0f, rng);
      gemms.push_back({dnnl::matmul(pd), src, packed, memory(dst_md, engine)});
    }
    stream.wait();
    std::vector<double> ms;
    for (int i = 0; i < warmup + runs; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      for (Prepared& g : gemms) {
        g.prim.execute(stream, {{DNNL_ARG_SRC, g.src}, {DNNL_ARG_WEIGHTS, g.weights}, {DNNL_ARG_DST, g.dst}});
      }
      stream.wait();
      const double t = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      if (i >= warmup) ms.push_back(t);
    }
    std::vector<double> sorted = ms;
    std::sort(sorted.begin(), sorted.end());
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    std::printf("{\"precision\": \"%s\", \"ms\": %.3f, \"runs_ms\": [", p.c_str(), sorted[(sorted.size() - 1) / 2]);
    for (size_t i = 0; i < ms.size(); ++i) std::printf("%s%.3f", i ? ", " : "", ms[i]);
    const char* threads = std::getenv("OMP_NUM_THREADS");
    std::printf("], \"threads\": %d, \"rss_mb\": %.1f}\n", threads ? std::atoi(threads) : 0, static_cast<double>(usage.ru_maxrss) / 1024.0);
    std::fflush(stdout);
  }
  return 0;
}
