// Fast kernels on Eigen's blocked GEMM (single-threaded, the ISA the build targets). Later work
// replaces the GEMM with packed-weight kernels picked by ISA at run time.
#include <Eigen/Dense>
#include <limits>

#include "runtime/kernels_impl.h"

namespace loopvla::kernels {
namespace fast {
namespace {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstStrided = Eigen::Map<const RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;
using Strided = Eigen::Map<RowMatrix, Eigen::Unaligned, Eigen::OuterStride<>>;

}  // namespace

void linear(const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y) {
  const Eigen::Map<const RowMatrix> X(x, rows, in);
  const Eigen::Map<const RowMatrix> W(w, out, in);
  Eigen::Map<RowMatrix> Y(y, rows, out);
  Y.noalias() = X * W.transpose();
  if (bias != nullptr) Y.rowwise() += Eigen::Map<const Eigen::RowVectorXf>(bias, out);
}

void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out) {
  const int64_t group = q_heads / kv_heads;
  RowMatrix scores(q_len, kv_len);
  for (int64_t h = 0; h < q_heads; ++h) {
    const int64_t kvh = h / group;
    const ConstStrided Q(q + h * head_dim, q_len, head_dim, Eigen::OuterStride<>(q_heads * head_dim));
    const ConstStrided K(k + kvh * head_dim, kv_len, head_dim, Eigen::OuterStride<>(kv_heads * head_dim));
    const ConstStrided V(v + kvh * v_dim, kv_len, v_dim, Eigen::OuterStride<>(kv_heads * v_dim));
    scores.noalias() = (Q * K.transpose()) * scale;
    for (int64_t t = 0; t < q_len; ++t) {
      auto row = scores.row(t);
      if (mask.kind != MaskKind::kNone) {
        for (int64_t j = 0; j < kv_len; ++j) {
          if (!mask_allows(mask, t, j)) row(j) = -std::numeric_limits<float>::infinity();
        }
      }
      const float max_score = row.maxCoeff();
      row = (row.array() - max_score).exp();
      row /= row.sum();
    }
    Strided O(out + h * v_dim, q_len, v_dim, Eigen::OuterStride<>(q_heads * v_dim));
    O.noalias() = scores * V;
  }
}

}  // namespace fast

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y) {
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w, out, bias, y);
  fast::linear(x, rows, in, w, out, bias, y);
}

void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out) {
  if (mode == Mode::kReference) {
    return reference::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
  }
  fast::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
}

}  // namespace loopvla::kernels
