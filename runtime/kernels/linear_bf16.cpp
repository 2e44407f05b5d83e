// The bf16 GEMM on AVX512-BF16 (VDPBF16PS), cache-blocked and threaded like the f32 one
// (linear.cpp; from the GEMM prototype): per thread, column tiles of 2 panels -> k blocks of
// kBlockPairs pairs (a tile's 64 KB of weights stay in L2) -> row tiles of 6 rows (24 zmm
// accumulators). x is rounded to bf16 pairs once per call while it is repacked into the context's
// scratch ([k block][row tile][pair][6] dwords). Same bits as reference::linear_bf16 (bf16.cpp):
// per output the chain over k pairs of VDPBF16PS steps from 0, K blocks reloading the exact
// partial sums, then + bias; threads split columns only. Where this file is built without
// AVX512-BF16 the portable path runs instead, split over the same threads.
#include <algorithm>

#include "runtime/kernels/bf16_math.h"
#include "runtime/kernels/internal.h"

#if defined(__AVX512BF16__) && defined(__AVX512F__)
#include <immintrin.h>
#define LOOPVLA_AVX512_BF16 1
#endif

namespace loopvla::kernels {
namespace fast {
namespace {

constexpr int64_t kMinThreadedWork = int64_t{1} << 20;  // as linear.cpp

ThreadPool* pool_for(const ExecContext& c, int64_t rows, int64_t in, int64_t out) {
  return rows * in * out >= kMinThreadedWork ? c.pool : nullptr;
}

// The portable path, its output columns split between threads by panels.
void portable(const ExecContext& c, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y) {
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  parallel_for(pool_for(c, rows, in, out), panels, [&](int64_t begin, int64_t end, int) {
    reference::linear_bf16(x, rows, in, packed, out, bias, y, begin * kLinearPanel, end * kLinearPanel);
  });
}

#if defined(LOOPVLA_AVX512_BF16)
constexpr int kTileRows = 6;
constexpr int kTilePanels = 2;
constexpr int64_t kBlockPairs = 256;
static_assert(kGemmRowTile % kTileRows == 0, "linear_context_scratch_floats rounds rows to kGemmRowTile");

int64_t row_tiles(int64_t rows) { return (rows + kTileRows - 1) / kTileRows; }

__mmask16 lane_mask(int64_t cols, int v) {
  const int64_t n = cols - v * 16;
  return n >= 16 ? __mmask16(0xffff) : n <= 0 ? __mmask16(0) : static_cast<__mmask16>((1u << n) - 1);
}

// One register tile over kcp k pairs: w is the first panel's pairs at this block (32 outputs x 2
// bf16 = 2 zmm per pair), xp the row tile's pairs (kTileRows dwords per pair). The tile always runs
// kTileRows rows (the packed x is zero-padded); padding rows are not stored.
template <int P>
void tile(const uint32_t* xp, const uint16_t* w, int64_t panel_stride, int64_t kcp, float* y, int64_t ldy, int rows, int64_t cols,
          bool first, bool last, const float* bias) {
  constexpr int V = 2 * P;
  __m512 acc[kTileRows][V];
  __mmask16 mask[V];
  for (int v = 0; v < V; ++v) mask[v] = lane_mask(cols, v);
  for (int r = 0; r < kTileRows; ++r) {
    for (int v = 0; v < V; ++v) acc[r][v] = (first || r >= rows) ? _mm512_setzero_ps() : _mm512_maskz_loadu_ps(mask[v], y + r * ldy + v * 16);
  }
  for (int64_t p = 0; p < kcp; ++p) {
    __m512bh b[V];
    for (int q = 0; q < P; ++q) {
      const uint16_t* wp = w + q * panel_stride + p * kLinearPanel * 2;
      b[2 * q] = reinterpret_cast<__m512bh>(_mm512_loadu_si512(wp));
      b[2 * q + 1] = reinterpret_cast<__m512bh>(_mm512_loadu_si512(wp + 32));
    }
    for (int r = 0; r < kTileRows; ++r) {
      const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(xp[p * kTileRows + r])));
      for (int v = 0; v < V; ++v) acc[r][v] = _mm512_dpbf16_ps(acc[r][v], a, b[v]);
    }
  }
  for (int r = 0; r < rows; ++r) {
    for (int v = 0; v < V; ++v) {
      __m512 out = acc[r][v];
      if (last && bias != nullptr) out = _mm512_add_ps(out, _mm512_maskz_loadu_ps(mask[v], bias + v * 16));
      _mm512_mask_storeu_ps(y + r * ldy + v * 16, mask[v], out);
    }
  }
}

// One row's pairs [p0, p0 + kcp) as bf16 pairs, written kTileRows dwords apart.
void convert_row(const float* src, int64_t in, int64_t p0, int64_t kcp, uint32_t* dst) {
  int64_t p = 0;
  for (; p + 8 <= kcp && 2 * (p0 + p) + 16 <= in; p += 8) {
    alignas(32) uint32_t pairs[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(pairs), reinterpret_cast<__m256i>(_mm512_cvtneps_pbh(_mm512_loadu_ps(src + 2 * (p0 + p)))));
    for (int i = 0; i < 8; ++i) dst[(p + i) * kTileRows] = pairs[i];
  }
  for (; p < kcp; ++p) {  // the tail (and odd in): the same conversion, scalar
    const int64_t k = 2 * (p0 + p);
    const uint32_t lo = bf16::from_float(src[k]), hi = k + 1 < in ? bf16::from_float(src[k + 1]) : 0u;
    dst[p * kTileRows] = lo | hi << 16;
  }
}

void pack_x(const float* x, int64_t rows, int64_t in, int64_t tile_begin, int64_t tile_end, uint32_t* xp) {
  const int64_t tiles = row_tiles(rows), pairs = bf16_pairs(in);
  for (int64_t pc = 0; pc < pairs; pc += kBlockPairs) {
    const int64_t kcp = std::min(kBlockPairs, pairs - pc);
    uint32_t* block = xp + pc * tiles * kTileRows;
    for (int64_t t = tile_begin; t < tile_end; ++t) {
      uint32_t* dst = block + t * kcp * kTileRows;
      for (int r = 0; r < kTileRows; ++r) {
        const int64_t row = t * kTileRows + r;
        if (row < rows) {
          convert_row(x + row * in, in, pc, kcp, dst + r);
        } else {
          for (int64_t p = 0; p < kcp; ++p) dst[p * kTileRows + r] = 0;
        }
      }
    }
  }
}

void column_tile(const uint32_t* xp, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y, int64_t ct) {
  const int64_t tiles = row_tiles(rows), pairs = bf16_pairs(in);
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  const int64_t panel_stride = pairs * kLinearPanel * 2;  // uint16 elements per panel
  const int64_t panel = ct * kTilePanels, col = panel * kLinearPanel;
  const int64_t cols = std::min<int64_t>(kTilePanels * kLinearPanel, out - col);
  const float* b = bias != nullptr ? bias + col : nullptr;
  for (int64_t pc = 0; pc < pairs; pc += kBlockPairs) {
    const int64_t kcp = std::min(kBlockPairs, pairs - pc);
    const bool first = pc == 0, last = pc + kcp == pairs;
    const uint16_t* w = packed + panel * panel_stride + pc * kLinearPanel * 2;
    for (int64_t t = 0; t < tiles; ++t) {
      const int r = static_cast<int>(std::min<int64_t>(kTileRows, rows - t * kTileRows));
      float* yt = y + t * kTileRows * out + col;
      const uint32_t* xt = xp + pc * tiles * kTileRows + t * kcp * kTileRows;
      if (panels - panel >= kTilePanels) {
        tile<kTilePanels>(xt, w, panel_stride, kcp, yt, out, r, cols, first, last, b);
      } else {
        tile<1>(xt, w, panel_stride, kcp, yt, out, r, cols, first, last, b);
      }
    }
  }
}

void avx512(const ExecContext& c, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y) {
  ThreadPool* pool = pool_for(c, rows, in, out);
  auto* xp = reinterpret_cast<uint32_t*>(c.scratch);  // round_up_rows(rows) * pairs dwords: within the f32 repack's size
  parallel_for(pool, row_tiles(rows), [&](int64_t begin, int64_t end, int) { pack_x(x, rows, in, begin, end, xp); });
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  parallel_for(pool, (panels + kTilePanels - 1) / kTilePanels, [&](int64_t begin, int64_t end, int) {
    for (int64_t ct = begin; ct < end; ++ct) column_tile(xp, rows, in, packed, out, bias, y, ct);
  });
}
#endif

}  // namespace

void linear_bf16(const ExecContext& c, Mode mode, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out,
                 const float* bias, float* y) {
#if defined(LOOPVLA_AVX512_BF16)
  if (mode == Mode::kFast) return avx512(c, x, rows, in, packed, out, bias, y);
#endif
  static_cast<void>(mode);
  portable(c, x, rows, in, packed, out, bias, y);
}

}  // namespace fast

bool bf16_gemm_uses_avx512() {
#if defined(LOOPVLA_AVX512_BF16)
  return true;
#else
  return false;
#endif
}

}  // namespace loopvla::kernels
