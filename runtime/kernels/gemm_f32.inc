// The fast f32 GEMM over weights packed once (pack_linear_weights: panels of kLinearPanel outputs,
// k-major), cache-blocked and threaded (gemm_driver.h's loop nest; from the GEMM prototype):
//   for each column tile of kTilePanels panels (a thread's contiguous range of them)
//     for each k block of kBlockK (the tile's kBlockK x 64 weights, 256 KB, stay in L2: blocks of
//     512 were 4-5% slower on the 2B shapes, the register tile's start and end costing more than L2)
//       for each row tile of kTileRows rows: the register tile, kBlockK multiply-adds deep
// Weights come from memory once per call; x (L2/L3) is re-read per column tile, from a repacked
// copy [k block][row tile][k][kTileRows] when the caller gives scratch (one contiguous stream for
// the tile's broadcasts), else in place (the single-threaded signature, which has no scratch).
//
// Bits: every output is the multiply-add chain over k = 0..in-1 from 0, then + bias (fused where
// the ISA has FMA: the avx2 and avx512 paths give the same bits, the portable one rounds twice).
// Weights are f32, or bf16 bits in the bf16 GEMM's pair layout (pack_bf16_linear_weights) widened
// to f32 as they are loaded: widening is exact, so both give the same bits for the same values.
// K blocking stores the partial sum to y and reloads it (exact), threads split output columns
// only and rows are independent, so the bits depend neither on the thread count nor on which rows
// are computed together. Included by isa_table.inc inside one ISA path's namespace; never allocates.
#include <algorithm>
#include <cstring>

#include "runtime/kernels/gemm_driver.h"
#include "runtime/kernels/internal.h"
#include "runtime/kernels/simd.h"

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace f32 {

using simd::kLanes;
using simd::load;
using simd::Vec;

using Bits32 = uint32_t __attribute__((vector_size(kLanes * sizeof(uint32_t))));

inline Vec as_floats(const Bits32& bits) {
  Vec v;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

// Elements (floats, or uint16 bf16 bits) of one panel of `in` inputs: k-major f32
// (pack_linear_weights), or bf16 pairs (pack_bf16_linear_weights: in rounded up to even).
inline int64_t panel_elements(const float*, int64_t in) { return in * kLinearPanel; }
inline int64_t panel_elements(const uint16_t*, int64_t in) { return bf16_pairs(in) * 2 * kLinearPanel; }

// Register tile: R rows x P panels, as many accumulators as the ISA has registers for.
#if defined(__AVX512F__)
constexpr int kTileRows = 6, kTilePanels = 2;  // 24 of 32 zmm accumulate
#else
constexpr int kTileRows = 3, kTilePanels = 1;  // 12 of 16 ymm accumulate
#endif
static_assert(kGemmRowTile % kTileRows == 0, "linear_context_scratch_floats rounds rows to kGemmRowTile");
constexpr int64_t kBlockK = 1024;
static_assert(kBlockK % 2 == 0, "a bf16 pair never straddles two k blocks");

int64_t row_tiles(int64_t rows) { return (rows + kTileRows - 1) / kTileRows; }

// One call's operands. xp: x repacked by pack_x (null: x read in place).
struct Gemm {
  const float* x;
  int64_t rows, in, out;
  const float* bias;
  float* y;
  const float* xp;
};

// acc[r][v] += x(r, k) * wv[v] for the tile's rows: one step of every output's chain.
template <int R, int kVecs, bool kPackedX>
inline void multiply_add(Vec (&acc)[R][kVecs], const float* xt, int64_t x_stride, int64_t k, const Vec (&wv)[kVecs]) {
  for (int r = 0; r < R; ++r) {
    const float xr = kPackedX ? xt[k * kTileRows + r] : xt[r * x_stride + k];
    for (int v = 0; v < kVecs; ++v) acc[r][v] += xr * wv[v];
  }
}

// The block's chains over f32 weights: step k reads kLinearPanel weights per panel.
template <int R, int P, bool kPackedX, int kVecs>
void block_chains(Vec (&acc)[R][kVecs], const float* xt, int64_t x_stride, const float* w, int64_t panel_stride, int64_t kc) {
  constexpr int kPanelVecs = kLinearPanel / kLanes;
  for (int64_t k = 0; k < kc; ++k) {
    Vec wv[kVecs];
    for (int p = 0; p < P; ++p) {
      for (int v = 0; v < kPanelVecs; ++v) wv[p * kPanelVecs + v] = load(w + p * panel_stride + k * kLinearPanel + v * kLanes);
    }
    multiply_add<R, kVecs, kPackedX>(acc, xt, x_stride, k, wv);
  }
}

// The same chains over bf16 pairs: one load gives kLanes outputs' weights for k and k + 1 (dword
// = w[k] | w[k + 1] << 16), widened exactly by a shift (k) and a mask (k + 1), half the widening
// work of loading 16-bit values. kc is even except in a last block of an odd `in`.
template <int R, int P, bool kPackedX, int kVecs>
void block_chains(Vec (&acc)[R][kVecs], const float* xt, int64_t x_stride, const uint16_t* w, int64_t panel_stride, int64_t kc) {
  constexpr int kPanelVecs = kLinearPanel / kLanes;
  for (int64_t k = 0; k < kc; k += 2) {
    Bits32 pairs[kVecs];
    for (int p = 0; p < P; ++p) {
      for (int v = 0; v < kPanelVecs; ++v) std::memcpy(&pairs[p * kPanelVecs + v], w + p * panel_stride + k * kLinearPanel + v * 2 * kLanes, sizeof(Bits32));
    }
    Vec wv[kVecs];
    for (int v = 0; v < kVecs; ++v) wv[v] = as_floats(pairs[v] << 16);
    multiply_add<R, kVecs, kPackedX>(acc, xt, x_stride, k, wv);
    if (k + 1 == kc) break;
    for (int v = 0; v < kVecs; ++v) wv[v] = as_floats(pairs[v] & 0xffff0000u);
    multiply_add<R, kVecs, kPackedX>(acc, xt, x_stride, k + 1, wv);
  }
}

// y[R rows, width columns] over one k block of kc: acc starts at 0 (first) or at y's partial sums,
// then the multiply-add chain over the block; the last block adds the bias. x: packed (xt[k *
// kTileRows + r]) or in place (xt[r * x_stride + k]).
template <int R, int P, bool kPackedX, class W>
void tile(const float* xt, int64_t x_stride, const W* w, int64_t panel_stride, int64_t kc, float* y, int64_t ldy, int64_t width,
          bool first, bool last, const float* bias) {
  constexpr int kVecs = P * kLinearPanel / kLanes;
  Vec acc[R][kVecs] = {};
  if (!first) {
    for (int r = 0; r < R; ++r) {
      float partial[P * kLinearPanel] = {};
      std::memcpy(partial, y + r * ldy, static_cast<size_t>(width) * sizeof(float));
      std::memcpy(acc[r], partial, sizeof partial);
    }
  }
  block_chains<R, P, kPackedX>(acc, xt, x_stride, w, panel_stride, kc);
  for (int r = 0; r < R; ++r) {
    float sums[P * kLinearPanel];
    std::memcpy(sums, acc[r], sizeof sums);
    if (last && bias != nullptr) {
      for (int64_t c = 0; c < width; ++c) y[r * ldy + c] = sums[c] + bias[c];
    } else {
      std::memcpy(y + r * ldy, sums, static_cast<size_t>(width) * sizeof(float));
    }
  }
}

// tile<R, P> for the rows (1..kTileRows) and panels (1..kTilePanels) a tile has.
template <int P, bool kPackedX, class W, int R = kTileRows>
void tile_rows(int rows, const float* xt, int64_t x_stride, const W* w, int64_t panel_stride, int64_t kc, float* y, int64_t ldy,
               int64_t width, bool first, bool last, const float* bias) {
  if constexpr (R > 0) {
    if (rows == R) return tile<R, P, kPackedX, W>(xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
    tile_rows<P, kPackedX, W, R - 1>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
  }
}

template <bool kPackedX, class W>
void any_tile(int panels, int rows, const float* xt, int64_t x_stride, const W* w, int64_t panel_stride, int64_t kc, float* y,
              int64_t ldy, int64_t width, bool first, bool last, const float* bias) {
  if (panels == kTilePanels) return tile_rows<kTilePanels, kPackedX, W>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
  tile_rows<1, kPackedX, W>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
}

// Column tile ct of the output.
template <class W>
void column_tile(const Gemm& g, int64_t ct, const W* packed) {
  const gemm::ColumnTile c = gemm::column_tile_at(ct, kTilePanels, g.out);
  const int64_t panel_stride = panel_elements(packed, g.in);
  const W* w = packed + c.panel * panel_stride;
  const float* bias = g.bias != nullptr ? g.bias + c.col : nullptr;
  const int64_t tiles = row_tiles(g.rows);
  gemm::for_each_block(g.in, kBlockK, tiles, [&](int64_t pc, int64_t kc, bool first, bool last, int64_t t) {
    const int rows = static_cast<int>(std::min<int64_t>(kTileRows, g.rows - t * kTileRows));
    float* yt = g.y + t * kTileRows * g.out + c.col;
    if (g.xp != nullptr) {
      const float* xt = g.xp + pc * tiles * kTileRows + t * kc * kTileRows;
      any_tile<true>(c.panels, rows, xt, 0, w + pc * kLinearPanel, panel_stride, kc, yt, g.out, c.width, first, last, bias);
    } else {
      const float* xt = g.x + t * kTileRows * g.in + pc;
      any_tile<false>(c.panels, rows, xt, g.in, w + pc * kLinearPanel, panel_stride, kc, yt, g.out, c.width, first, last, bias);
    }
  });
}

// Row tiles [tile_begin, tile_end) of x into [k block][row tile][k][kTileRows], zero rows past `rows`.
void pack_x(const float* x, int64_t rows, int64_t in, int64_t tile_begin, int64_t tile_end, float* xp) {
  const int64_t tiles = row_tiles(rows);
  for (int64_t pc = 0; pc < in; pc += kBlockK) {
    const int64_t kc = std::min(kBlockK, in - pc);
    float* block = xp + pc * tiles * kTileRows;
    for (int64_t t = tile_begin; t < tile_end; ++t) {
      float* dst = block + t * kc * kTileRows;
      for (int r = 0; r < kTileRows; ++r) {
        const int64_t row = t * kTileRows + r;
        const float* src = x + row * in + pc;
        for (int64_t k = 0; k < kc; ++k) dst[k * kTileRows + r] = row < rows ? src[k] : 0.0f;
      }
    }
  }
}

template <class W>
void linear_packed(const float* x, int64_t rows, int64_t in, const W* packed, int64_t out, const float* bias, float* y) {
  const Gemm g{x, rows, in, out, bias, y, nullptr};
  for (int64_t ct = 0; ct < gemm::column_tile_count(out, kTilePanels); ++ct) column_tile(g, ct, packed);
}

template <class W>
void linear_packed_threaded(const ExecContext& c, const float* x, int64_t rows, int64_t in, const W* packed, int64_t out, const float* bias,
                            float* y) {
  ThreadPool* pool = gemm::pool_for(c, rows, in, out);
  parallel_for(pool, row_tiles(rows), [&](int64_t begin, int64_t end, int) { pack_x(x, rows, in, begin, end, c.scratch); });
  const Gemm g{x, rows, in, out, bias, y, c.scratch};
  parallel_for(pool, gemm::column_tile_count(out, kTilePanels), [&](int64_t begin, int64_t end, int) {
    for (int64_t ct = begin; ct < end; ++ct) column_tile(g, ct, packed);
  });
}

}  // namespace f32
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
