// The bf16 GEMM on AVX512-BF16 (VDPBF16PS), cache-blocked and threaded like the f32 one
// (gemm_driver.h's loop nest; from the GEMM prototype): per thread, column tiles of 2 panels ->
// k blocks of kBlockPairs pairs (a tile's 256 KB of weights stay in L2; blocks of 256 pairs were
// 5-8% slower on the 2B shapes) -> row tiles of 6 rows
// (24 zmm accumulators). x is rounded to bf16 pairs once per call while it is repacked into the
// context's scratch ([k block][row tile][pair][6] dwords, written and read as bytes: the scratch
// holds floats). Same bits as reference::linear_bf16 (bf16.cpp): per output the chain over k
// pairs of VDPBF16PS steps from 0, K blocks reloading the exact partial sums, then + bias;
// threads split columns only. On a path without AVX512-BF16 the portable GEMM runs instead,
// split over the same threads. Included by isa_table.inc inside one ISA path's namespace.
#include <algorithm>
#include <cstring>

#include "runtime/kernels/bf16_math.h"
#include "runtime/kernels/gemm_driver.h"
#include "runtime/kernels/internal.h"

#if defined(__AVX512BF16__) && defined(__AVX512F__)
#include <immintrin.h>
#define LOOPVLA_AVX512_BF16 1
#endif

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace bf16_gemm {

// The portable path, its output columns split between threads by panels.
void portable(const ExecContext& c, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y) {
  parallel_for(gemm::pool_for(c, rows, in, out), gemm::panel_count(out), [&](int64_t begin, int64_t end, int) {
    reference::linear_bf16(x, rows, in, packed, out, bias, y, begin * kLinearPanel, end * kLinearPanel);
  });
}

#if defined(LOOPVLA_AVX512_BF16)
constexpr bool kUsesAvx512 = true;
constexpr int kTileRows = 6;
constexpr int kTilePanels = 2;
constexpr int64_t kBlockPairs = 1024;
static_assert(kGemmRowTile % kTileRows == 0, "linear_context_scratch_floats rounds rows to kGemmRowTile");

int64_t row_tiles(int64_t rows) { return (rows + kTileRows - 1) / kTileRows; }

// The repacked x: dword i (two bf16) at bytes 4i..4i+3 of the scratch.
inline void store_pair(std::byte* xp, int64_t i, uint32_t pair) { std::memcpy(xp + 4 * i, &pair, sizeof pair); }
inline uint32_t load_pair(const std::byte* xp, int64_t i) {
  uint32_t pair;
  std::memcpy(&pair, xp + 4 * i, sizeof pair);
  return pair;
}

__mmask16 lane_mask(int64_t cols, int v) {
  const int64_t n = cols - v * 16;
  return n >= 16 ? __mmask16(0xffff) : n <= 0 ? __mmask16(0) : static_cast<__mmask16>((1u << n) - 1);
}

// One register tile over kcp k pairs: w is the first panel's pairs at this block (32 outputs x 2
// bf16 = 2 zmm per pair), xp the row tile's pairs (kTileRows dwords per pair). The tile always runs
// kTileRows rows (the packed x is zero-padded); padding rows are not stored.
template <int P>
void tile(const std::byte* xp, const uint16_t* w, int64_t panel_stride, int64_t kcp, float* y, int64_t ldy, int rows, int64_t cols,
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
      const __m512bh a = reinterpret_cast<__m512bh>(_mm512_set1_epi32(static_cast<int>(load_pair(xp, p * kTileRows + r))));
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

// One row's pairs [p0, p0 + kcp) as bf16 pairs, written kTileRows dwords apart from dword `at`.
void convert_row(const float* src, int64_t in, int64_t p0, int64_t kcp, std::byte* xp, int64_t at) {
  int64_t p = 0;
  for (; p + 8 <= kcp && 2 * (p0 + p) + 16 <= in; p += 8) {
    alignas(32) uint32_t pairs[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(pairs), reinterpret_cast<__m256i>(_mm512_cvtneps_pbh(_mm512_loadu_ps(src + 2 * (p0 + p)))));
    for (int i = 0; i < 8; ++i) store_pair(xp, at + (p + i) * kTileRows, pairs[i]);
  }
  for (; p < kcp; ++p) {  // the tail (and odd in): the same conversion, scalar
    const int64_t k = 2 * (p0 + p);
    const uint32_t lo = bf16::from_float(src[k]), hi = k + 1 < in ? bf16::from_float(src[k + 1]) : 0u;
    store_pair(xp, at + p * kTileRows, lo | hi << 16);
  }
}

void pack_x(const float* x, int64_t rows, int64_t in, int64_t tile_begin, int64_t tile_end, std::byte* xp) {
  const int64_t tiles = row_tiles(rows), pairs = bf16_pairs(in);
  for (int64_t pc = 0; pc < pairs; pc += kBlockPairs) {
    const int64_t kcp = std::min(kBlockPairs, pairs - pc);
    const int64_t block = pc * tiles * kTileRows;
    for (int64_t t = tile_begin; t < tile_end; ++t) {
      for (int r = 0; r < kTileRows; ++r) {
        const int64_t row = t * kTileRows + r, at = block + t * kcp * kTileRows + r;
        if (row < rows) {
          convert_row(x + row * in, in, pc, kcp, xp, at);
        } else {
          for (int64_t p = 0; p < kcp; ++p) store_pair(xp, at + p * kTileRows, 0);
        }
      }
    }
  }
}

void column_tile(const std::byte* xp, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y, int64_t ct) {
  const int64_t tiles = row_tiles(rows), pairs = bf16_pairs(in);
  const int64_t panel_stride = pairs * kLinearPanel * 2;  // uint16 elements per panel
  const gemm::ColumnTile c = gemm::column_tile_at(ct, kTilePanels, out);
  const float* b = bias != nullptr ? bias + c.col : nullptr;
  gemm::for_each_block(pairs, kBlockPairs, tiles, [&](int64_t pc, int64_t kcp, bool first, bool last, int64_t t) {
    const uint16_t* w = packed + c.panel * panel_stride + pc * kLinearPanel * 2;
    const int r = static_cast<int>(std::min<int64_t>(kTileRows, rows - t * kTileRows));
    float* yt = y + t * kTileRows * out + c.col;
    const std::byte* xt = xp + 4 * (pc * tiles * kTileRows + t * kcp * kTileRows);
    if (c.panels == kTilePanels) {
      tile<kTilePanels>(xt, w, panel_stride, kcp, yt, out, r, c.width, first, last, b);
    } else {
      tile<1>(xt, w, panel_stride, kcp, yt, out, r, c.width, first, last, b);
    }
  });
}

void fast(const ExecContext& c, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y) {
  ThreadPool* pool = gemm::pool_for(c, rows, in, out);
  auto* xp = reinterpret_cast<std::byte*>(c.scratch);  // round_up_rows(rows) * pairs dwords: within the f32 repack's size
  parallel_for(pool, row_tiles(rows), [&](int64_t begin, int64_t end, int) { pack_x(x, rows, in, begin, end, xp); });
  parallel_for(pool, gemm::column_tile_count(out, kTilePanels), [&](int64_t begin, int64_t end, int) {
    for (int64_t ct = begin; ct < end; ++ct) column_tile(xp, rows, in, packed, out, bias, y, ct);
  });
}
#else
constexpr bool kUsesAvx512 = false;
#endif

void linear_bf16(const ExecContext& c, Mode mode, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out,
                 const float* bias, float* y) {
#if defined(LOOPVLA_AVX512_BF16)
  if (mode == Mode::kFast) return fast(c, x, rows, in, packed, out, bias, y);
#endif
  static_cast<void>(mode);
  portable(c, x, rows, in, packed, out, bias, y);
}

}  // namespace bf16_gemm
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE

#undef LOOPVLA_AVX512_BF16
