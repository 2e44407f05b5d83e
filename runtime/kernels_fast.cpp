// Fast kernels: a register-tiled GEMM and a row-at-a-time attention, written with GCC/Clang vector
// extensions so the compiler maps them onto the ISA this file is built for (AVX-512, AVX2/FMA or
// SSE). They never allocate: generated runtimes call them inside a step that must not touch the
// heap, and the interpreter calls the very same functions, which is what makes the two
// bit-identical.
//
// `linear` reads weights packed once (pack_linear_weights: panels of kLinearPanel outputs, k-major)
// so its inner loop is a broadcast-multiply-add over contiguous weight rows.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "runtime/kernels_impl.h"

namespace loopvla::kernels {
namespace fast {
namespace {

#if defined(__AVX512F__)
constexpr int kLanes = 16;
#else
constexpr int kLanes = 8;
#endif
using Vec = float __attribute__((vector_size(kLanes * sizeof(float))));

inline Vec load(const float* p) {
  Vec v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// Register tile: R rows x P panels, as many accumulators as the ISA has registers for.
#if defined(__AVX512F__)
constexpr int kTileRows = 6, kTilePanels = 2;  // 24 of 32 zmm accumulate
#else
constexpr int kTileRows = 3, kTilePanels = 1;  // 12 of 16 ymm accumulate
#endif

// y[R rows, P panels' outputs] for rows x[0..R): acc = fma chain over k of x[r, k] times the
// packed panel row k. Each output element is the plain sequential dot product (with FMA where the
// ISA has it), whatever tile computed it.
template <int R, int P>
void tile(const float* x, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t y_stride) {
  constexpr int kVecs = kLinearPanel / kLanes;
  Vec acc[R][P * kVecs] = {};
  for (int64_t k = 0; k < in; ++k) {
    Vec wv[P * kVecs];
    for (int p = 0; p < P; ++p) {
      for (int v = 0; v < kVecs; ++v) wv[p * kVecs + v] = load(panels + (p * in + k) * kLinearPanel + v * kLanes);
    }
    for (int r = 0; r < R; ++r) {
      const float xr = x[r * in + k];
      for (int v = 0; v < P * kVecs; ++v) acc[r][v] += xr * wv[v];
    }
  }
  const int64_t width = std::min<int64_t>(P * kLinearPanel, out_left);
  for (int r = 0; r < R; ++r) {
    float sums[P * kLinearPanel];
    std::memcpy(sums, acc[r], sizeof sums);
    for (int64_t c = 0; c < width; ++c) y[r * y_stride + c] = bias != nullptr ? sums[c] + bias[c] : sums[c];
  }
}

// The last rows (fewer than kTileRows) of a panel block.
template <int P, int R = kTileRows - 1>
void tail_rows(int rows, const float* x, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t y_stride) {
  if constexpr (R > 0) {
    if (rows == R) return tile<R, P>(x, in, panels, out_left, bias, y, y_stride);
    tail_rows<P, R - 1>(rows, x, in, panels, out_left, bias, y, y_stride);
  }
}

template <int P>
void panel_block(const float* x, int64_t rows, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t out) {
  int64_t r = 0;
  for (; r + kTileRows <= rows; r += kTileRows) tile<kTileRows, P>(x + r * in, in, panels, out_left, bias, y + r * out, out);
  if (r < rows) tail_rows<P>(static_cast<int>(rows - r), x + r * in, in, panels, out_left, bias, y + r * out, out);
}

// Pairwise lane sum in a fixed order.
inline float lane_sum(Vec v) {
  float lanes[kLanes];
  std::memcpy(lanes, &v, sizeof lanes);
  for (int width = kLanes / 2; width > 0; width /= 2) {
    for (int i = 0; i < width; ++i) lanes[i] += lanes[i + width];
  }
  return lanes[0];
}

inline float dot(const float* a, const float* b, int64_t n) {
  Vec acc = {};
  int64_t i = 0;
  for (; i + kLanes <= n; i += kLanes) acc += load(a + i) * load(b + i);
  float sum = lane_sum(acc);
  for (; i < n; ++i) sum += a[i] * b[i];
  return sum;
}

}  // namespace

void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y) {
  // A block of panels (in x 64 floats: 512 KB at in = 2048) stays in L2 while every block of rows
  // passes over it.
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  int64_t p = 0;
  for (; p + kTilePanels <= panels; p += kTilePanels) {
    const int64_t first = p * kLinearPanel;
    panel_block<kTilePanels>(x, rows, in, packed + first * in, out - first, bias ? bias + first : nullptr, y + first, out);
  }
  for (; p < panels; ++p) {
    const int64_t first = p * kLinearPanel;
    panel_block<1>(x, rows, in, packed + first * in, out - first, bias ? bias + first : nullptr, y + first, out);
  }
}

void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scores) {
  const int64_t group = q_heads / kv_heads;
  for (int64_t t = 0; t < q_len; ++t) {
    for (int64_t h = 0; h < q_heads; ++h) {
      const int64_t kvh = h / group;
      const float* qt = q + (t * q_heads + h) * head_dim;
      float max_score = -std::numeric_limits<float>::infinity();
      for (int64_t j = 0; j < kv_len; ++j) {
        scores[j] = mask_allows(mask, t, j) ? dot(qt, k + (j * kv_heads + kvh) * head_dim, head_dim) * scale
                                            : -std::numeric_limits<float>::infinity();
        max_score = std::max(max_score, scores[j]);
      }
      float total = 0;
      for (int64_t j = 0; j < kv_len; ++j) {
        scores[j] = scores[j] == -std::numeric_limits<float>::infinity() ? 0.0f : std::exp(scores[j] - max_score);
        total += scores[j];
      }
      float* ot = out + (t * q_heads + h) * v_dim;
      std::fill(ot, ot + v_dim, 0.0f);
      for (int64_t j = 0; j < kv_len; ++j) {
        if (scores[j] == 0.0f) continue;
        const float* vj = v + (j * kv_heads + kvh) * v_dim;
        for (int64_t d = 0; d < v_dim; ++d) ot[d] += scores[j] * vj[d];
      }
      const float inv_total = 1.0f / total;
      for (int64_t d = 0; d < v_dim; ++d) ot[d] *= inv_total;
    }
  }
}

}  // namespace fast

void pack_linear_weights(const float* w, int64_t out, int64_t in, float* packed) {
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    float* panel = packed + first * in;
    for (int64_t k = 0; k < in; ++k) {
      for (int64_t c = 0; c < kLinearPanel; ++c) panel[k * kLinearPanel + c] = first + c < out ? w[(first + c) * in + k] : 0.0f;
    }
  }
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y) {
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  fast::linear_packed(x, rows, in, w.packed, out, bias, y);
}

void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch) {
  if (mode == Mode::kReference) {
    return reference::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
  }
  fast::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out, scratch);
}

}  // namespace loopvla::kernels
