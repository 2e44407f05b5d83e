// The single-threaded f32 kernel runtime/kernels/linear.cpp had before the blocked, threaded driver
// (a copy, kept only as bench_gemm's baseline; same packed layout, same bits).
#include "bench/legacy_linear.h"

#include "runtime/kernels/simd.h"

#include <algorithm>
#include <cstring>

namespace legacy {
namespace {
constexpr int64_t kLinearPanel = 32;
using loopvla::kernels::fast::kLanes;
using loopvla::kernels::fast::load;
using loopvla::kernels::fast::Vec;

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

}  // namespace legacy
