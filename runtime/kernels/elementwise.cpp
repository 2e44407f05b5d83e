// Kernels with a single implementation: their cost is memory-bound and the loop is already what a
// fast path would be. silu and gelu_tanh are the exceptions: their exponential is the active ISA
// path's (activation_fast.inc), with double-precision references beside them for the tests.
#include <cmath>
#include <cstring>

#include "runtime/kernels/internal.h"

namespace loopvla::kernels {

namespace {

// sum of term(x[i]) in double: eight interleaved partial sums (i mod 8), then combined pairwise in
// a fixed order. The order is the code's, so every ISA and compiler gives the same bits; the eight
// chains vectorize, where one sequential chain waited on each add's latency (a third of a 2B
// layer's non-GEMM time in RMSNorm; LayerNorm's two sums, mean and variance, likewise).
template <class Term>
double sum_of(const float* x, int64_t n, Term term) {
  constexpr int kLanes = 8;
  double lanes[kLanes] = {};
  int64_t i = 0;
  for (; i + kLanes <= n; i += kLanes) {
    for (int l = 0; l < kLanes; ++l) lanes[l] += term(x[i + l]);
  }
  for (int l = 0; i < n; ++i, ++l) lanes[l] += term(x[i]);
  return ((lanes[0] + lanes[4]) + (lanes[2] + lanes[6])) + ((lanes[1] + lanes[5]) + (lanes[3] + lanes[7]));
}

// The squares are exact in double (24-bit by 24-bit mantissas).
double sum_of_squares(const float* x, int64_t n) {
  return sum_of(x, n, [](float v) { return static_cast<double>(v) * v; });
}

}  // namespace

void rms_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, double eps, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * dim;
    const double sum = sum_of_squares(xr, dim);
    const float inv = static_cast<float>(1.0 / std::sqrt(sum / static_cast<double>(dim) + eps));
    float* yr = y + r * dim;
    for (int64_t i = 0; i < dim; ++i) yr[i] = gamma[i] * (xr[i] * inv);
  }
}

void add_rms_norm(const float* a, const float* b, int64_t rows, int64_t dim, const float* gamma, double eps, float* sum, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    add(a + r * dim, b + r * dim, sum + r * dim, dim);
    rms_norm(sum + r * dim, 1, dim, gamma, eps, y + r * dim);
  }
}

void layer_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, const float* beta, double eps, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * dim;
    const double mean = sum_of(xr, dim, [](float v) { return static_cast<double>(v); }) / static_cast<double>(dim);
    const double var = sum_of(xr, dim, [mean](float v) { return (v - mean) * (v - mean); }) / static_cast<double>(dim);
    // The normalization in float (the statistics in double), as PyTorch's float LayerNorm: one
    // vectorizable pass (x - mean loses digits only where |mean| dwarfs the row's spread).
    const float mean_f = static_cast<float>(mean), inv = static_cast<float>(1.0 / std::sqrt(var + eps));
    float* yr = y + r * dim;
    for (int64_t i = 0; i < dim; ++i) yr[i] = (xr[i] - mean_f) * inv * gamma[i] + beta[i];
  }
}

void relu(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] > 0.0f ? x[i] : 0.0f;
}

void sigmoid(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = 1.0f / (1.0f + std::exp(-x[i]));
}

void add(const float* a, const float* b, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] + b[i];
}

void mul(const float* a, const float* b, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = a[i] * b[i];
}

void silu(const float* x, float* y, int64_t n) { fast_kernels().silu(x, y, n); }

namespace reference {

void silu(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = static_cast<float>(x[i] / (1.0 + std::exp(-static_cast<double>(x[i]))));
}

// (0.5 v (1 + tanh u) as v / (1 + e^-2u): the same function without 1 + tanh u's cancellation,
// which even in double loses every digit once v is below about -6.)
void gelu_tanh(const float* x, float* y, int64_t n) {
  constexpr double kSqrt2OverPi = 0.79788456080286535588;
  for (int64_t i = 0; i < n; ++i) {
    const double v = x[i];
    y[i] = static_cast<float>(v / (1.0 + std::exp(-2.0 * kSqrt2OverPi * (v + 0.044715 * v * v * v))));
  }
}

void gelu(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = static_cast<float>(0.5 * x[i] * std::erfc(-static_cast<double>(x[i]) / std::sqrt(2.0)));
}

}  // namespace reference

void gelu(const float* x, float* y, int64_t n) { fast_kernels().gelu(x, y, n); }

void gelu_tanh(const float* x, float* y, int64_t n) { fast_kernels().gelu_tanh(x, y, n); }

void embed(const float* table, int64_t hidden, const int64_t* ids, int64_t count, float* y) {
  for (int64_t t = 0; t < count; ++t) {
    const float* row = table + ids[t] * hidden;
    for (int64_t i = 0; i < hidden; ++i) y[t * hidden + i] = row[i];
  }
}

void embed_bf16(const uint16_t* table, int64_t hidden, const int64_t* ids, int64_t count, float* y) {
  for (int64_t t = 0; t < count; ++t) {
    const uint16_t* row = table + ids[t] * hidden;
    float* out = y + t * hidden;
    for (int64_t i = 0; i < hidden; ++i) {
      const uint32_t bits = static_cast<uint32_t>(row[i]) << 16;  // a bf16 is the high half of its f32
      std::memcpy(out + i, &bits, sizeof bits);
    }
  }
}

}  // namespace loopvla::kernels
