// Scalar reference kernels: plain loops with double accumulation. The oracle for the fast path.
#include <cmath>
#include <limits>
#include <vector>

#include "runtime/kernels/bf16_math.h"
#include "runtime/kernels/internal.h"

namespace loopvla::kernels::reference {

void linear(const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t o = 0; o < out; ++o) {
      double sum = bias ? bias[o] : 0.0;
      for (int64_t i = 0; i < in; ++i) sum += static_cast<double>(x[r * in + i]) * w[o * in + i];
      y[r * out + o] = static_cast<float>(sum);
    }
  }
}

void linear_packed_bf16_values(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    for (int64_t o = 0; o < out; ++o) {
      // w[o, k] at column[k / 2 * 2 * kLinearPanel + k % 2] (pack_bf16_linear_weights' pairs)
      const uint16_t* column = packed + (o / kLinearPanel) * bf16_pairs(in) * 2 * kLinearPanel + o % kLinearPanel * 2;
      double sum = bias ? bias[o] : 0.0;
      for (int64_t i = 0; i < in; ++i) {
        sum += static_cast<double>(x[r * in + i]) * bf16::from_bits(uint32_t{column[i / 2 * 2 * kLinearPanel + i % 2]} << 16);  // widened: exact
      }
      y[r * out + o] = static_cast<float>(sum);
    }
  }
}

void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out) {
  const int64_t group = q_heads / kv_heads;
  std::vector<double> scores(static_cast<size_t>(kv_len));
  for (int64_t h = 0; h < q_heads; ++h) {
    const int64_t kvh = h / group;
    for (int64_t t = 0; t < q_len; ++t) {
      const float* qt = q + (t * q_heads + h) * head_dim;
      double max_score = -std::numeric_limits<double>::infinity();
      for (int64_t j = 0; j < kv_len; ++j) {
        if (!mask_allows(mask, t, j)) continue;
        const float* kj = k + (j * kv_heads + kvh) * head_dim;
        double dot = 0;
        for (int64_t d = 0; d < head_dim; ++d) dot += static_cast<double>(qt[d]) * kj[d];
        scores[static_cast<size_t>(j)] = dot * scale;
        max_score = std::max(max_score, scores[static_cast<size_t>(j)]);
      }
      double total = 0;
      for (int64_t j = 0; j < kv_len; ++j) {
        double& s = scores[static_cast<size_t>(j)];
        s = mask_allows(mask, t, j) ? std::exp(s - max_score) : 0.0;
        total += s;
      }
      float* ot = out + (t * q_heads + h) * v_dim;
      for (int64_t d = 0; d < v_dim; ++d) {
        double acc = 0;
        for (int64_t j = 0; j < kv_len; ++j) acc += scores[static_cast<size_t>(j)] * v[(j * kv_heads + kvh) * v_dim + d];
        ot[d] = static_cast<float>(acc / total);
      }
    }
  }
}

}  // namespace loopvla::kernels::reference
