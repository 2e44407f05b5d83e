// The fast f32 GEMM over weights packed once (pack_linear_weights: panels of kLinearPanel outputs,
// k-major), cache-blocked and threaded (from the GEMM prototype, /work/proto/gemm):
//   for each column tile of kTilePanels panels (a thread's contiguous range of them)
//     for each k block of kBlockK (the tile's kBlockK x 64 weights, 128 KB, stay in L2)
//       for each row tile of kTileRows rows: the register tile, kBlockK multiply-adds deep
// Weights come from memory once per call; x (L2/L3) is re-read per column tile, from a repacked
// copy [k block][row tile][k][kTileRows] when the caller gives scratch (one contiguous stream for
// the tile's broadcasts), else in place (the single-threaded signature, which has no scratch).
//
// Bits: every output is the fused multiply-add chain over k = 0..in-1 from 0, then + bias, as the
// kernel this replaces computed it. K blocking stores the partial sum to y and reloads it (exact),
// threads split output columns only and rows are independent, so the bits depend neither on the
// thread count nor on which rows are computed together. Quantized weights are dequantized per
// column tile into the same layout (the products dequantize_int8/int4 compute). Written with
// vector extensions (runtime/kernels/simd.h) for the ISA this file is built for; never allocates.
#include <algorithm>
#include <cstring>

#include "runtime/kernels/internal.h"
#include "runtime/kernels/simd.h"

namespace loopvla::kernels {
namespace fast {
namespace {

// Register tile: R rows x P panels, as many accumulators as the ISA has registers for.
#if defined(__AVX512F__)
constexpr int kTileRows = 6, kTilePanels = 2;  // 24 of 32 zmm accumulate
#else
constexpr int kTileRows = 3, kTilePanels = 1;  // 12 of 16 ymm accumulate
#endif
static_assert(kGemmRowTile % kTileRows == 0, "linear_context_scratch_floats rounds rows to kGemmRowTile");
static_assert(kTilePanels <= kQuantizedPanelBlock, "a thread's panel scratch holds one column tile");
constexpr int64_t kBlockK = 512;
// Below this many multiply-adds a call runs on the caller's thread: waking workers costs more.
constexpr int64_t kMinThreadedWork = int64_t{1} << 20;

int64_t row_tiles(int64_t rows) { return (rows + kTileRows - 1) / kTileRows; }

// One call's operands. xp: x repacked by pack_x (null: x read in place).
struct Gemm {
  const float* x;
  int64_t rows, in, out;
  const float* bias;
  float* y;
  const float* xp;
  int64_t panels() const { return (out + kLinearPanel - 1) / kLinearPanel; }
  int64_t column_tiles() const { return (panels() + kTilePanels - 1) / kTilePanels; }
};

// y[R rows, width columns] over one k block of kc: acc starts at 0 (first) or at y's partial sums,
// then the multiply-add chain over the block; the last block adds the bias. x: packed (xt[k *
// kTileRows + r]) or in place (xt[r * x_stride + k]).
template <int R, int P, bool kPackedX>
void tile(const float* xt, int64_t x_stride, const float* w, int64_t panel_stride, int64_t kc, float* y, int64_t ldy, int64_t width,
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
  for (int64_t k = 0; k < kc; ++k) {
    Vec wv[kVecs];
    for (int p = 0; p < P; ++p) {
      for (int v = 0; v < kLinearPanel / kLanes; ++v) wv[p * (kLinearPanel / kLanes) + v] = load(w + p * panel_stride + k * kLinearPanel + v * kLanes);
    }
    for (int r = 0; r < R; ++r) {
      const float xr = kPackedX ? xt[k * kTileRows + r] : xt[r * x_stride + k];
      for (int v = 0; v < kVecs; ++v) acc[r][v] += xr * wv[v];
    }
  }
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
template <int P, bool kPackedX, int R = kTileRows>
void tile_rows(int rows, const float* xt, int64_t x_stride, const float* w, int64_t panel_stride, int64_t kc, float* y, int64_t ldy,
               int64_t width, bool first, bool last, const float* bias) {
  if constexpr (R > 0) {
    if (rows == R) return tile<R, P, kPackedX>(xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
    tile_rows<P, kPackedX, R - 1>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
  }
}

template <bool kPackedX>
void any_tile(int panels, int rows, const float* xt, int64_t x_stride, const float* w, int64_t panel_stride, int64_t kc, float* y,
              int64_t ldy, int64_t width, bool first, bool last, const float* bias) {
  if (panels == kTilePanels) return tile_rows<kTilePanels, kPackedX>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
  tile_rows<1, kPackedX>(rows, xt, x_stride, w, panel_stride, kc, y, ldy, width, first, last, bias);
}

// Column tile ct of the output, from weights `w` (the tile's first panel; panels in * 32 apart).
void column_tile(const Gemm& g, int64_t ct, const float* w) {
  const int64_t panel = ct * kTilePanels, col = panel * kLinearPanel;
  const int panels = static_cast<int>(std::min<int64_t>(kTilePanels, g.panels() - panel));
  const int64_t width = std::min<int64_t>(panels * kLinearPanel, g.out - col);
  const int64_t panel_stride = g.in * kLinearPanel;
  const float* bias = g.bias != nullptr ? g.bias + col : nullptr;
  const int64_t tiles = row_tiles(g.rows);
  for (int64_t pc = 0; pc < g.in; pc += kBlockK) {
    const int64_t kc = std::min(kBlockK, g.in - pc);
    const bool first = pc == 0, last = pc + kc == g.in;
    for (int64_t t = 0; t < tiles; ++t) {
      const int rows = static_cast<int>(std::min<int64_t>(kTileRows, g.rows - t * kTileRows));
      float* yt = g.y + t * kTileRows * g.out + col;
      if (g.xp != nullptr) {
        const float* xt = g.xp + pc * tiles * kTileRows + t * kc * kTileRows;
        any_tile<true>(panels, rows, xt, 0, w + pc * kLinearPanel, panel_stride, kc, yt, g.out, width, first, last, bias);
      } else {
        const float* xt = g.x + t * kTileRows * g.in + pc;
        any_tile<false>(panels, rows, xt, g.in, w + pc * kLinearPanel, panel_stride, kc, yt, g.out, width, first, last, bias);
      }
    }
  }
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

// Panels [first, first + count) of `q` dequantized into the packed f32 layout at `dst`: each value
// is float(code) * scale, the product dequantize_int8/int4 compute, so the GEMM sees the same bits.
void dequantize_panels(const QuantizedPanels& q, int64_t in, int64_t first, int count, float* dst) {
  const int64_t groups = in / q.group;
  for (int p = 0; p < count; ++p) {
    const int64_t panel = first + p;
    float* out = dst + p * in * kLinearPanel;
    for (int64_t g = 0; g < groups; ++g) {
      const float* s = q.scales + (panel * groups + g) * kLinearPanel;
      for (int64_t k = g * q.group; k < (g + 1) * q.group; ++k) {
        float* row = out + k * kLinearPanel;
        if (q.bits == 8) {
          const auto* codes = reinterpret_cast<const int8_t*>(q.codes) + (panel * in + k) * kLinearPanel;
          for (int c = 0; c < kLinearPanel; ++c) row[c] = static_cast<float>(codes[c]) * s[c];
        } else {
          const uint8_t* codes = q.codes + (panel * in + k) * kLinearPanel / 2;
          for (int j = 0; j < kLinearPanel / 2; ++j) {
            const auto low = static_cast<int8_t>(static_cast<int8_t>(codes[j] << 4) >> 4);  // sign-extended nibbles
            const auto high = static_cast<int8_t>(static_cast<int8_t>(codes[j]) >> 4);
            row[2 * j] = static_cast<float>(low) * s[2 * j];
            row[2 * j + 1] = static_cast<float>(high) * s[2 * j + 1];
          }
        }
      }
    }
  }
}

// Column tiles [begin, end) of a quantized product, each dequantized into `panels` first.
void quantized_column_tiles(const Gemm& g, const QuantizedPanels& q, int64_t begin, int64_t end, float* panels) {
  for (int64_t ct = begin; ct < end; ++ct) {
    const int64_t first = ct * kTilePanels;
    dequantize_panels(q, g.in, first, static_cast<int>(std::min<int64_t>(kTilePanels, g.panels() - first)), panels);
    column_tile(g, ct, panels);
  }
}

ThreadPool* pool_for(const ExecContext& c, int64_t rows, int64_t in, int64_t out) {
  return rows * in * out >= kMinThreadedWork ? c.pool : nullptr;
}

// x repacked into the context's scratch by all threads; returns the floats used.
int64_t repack_x(ThreadPool* pool, const float* x, int64_t rows, int64_t in, float* scratch) {
  parallel_for(pool, row_tiles(rows), [&](int64_t begin, int64_t end, int) { pack_x(x, rows, in, begin, end, scratch); });
  return round_up_rows(rows) * in;
}

}  // namespace

void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y) {
  const Gemm g{x, rows, in, out, bias, y, nullptr};
  for (int64_t ct = 0; ct < g.column_tiles(); ++ct) column_tile(g, ct, packed + ct * kTilePanels * in * kLinearPanel);
}

void linear_quantized(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y) {
  const Gemm g{x, rows, in, out, bias, y, nullptr};
  quantized_column_tiles(g, q, 0, g.column_tiles(), q.panel_scratch);
}

void linear_packed(const ExecContext& c, const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y) {
  ThreadPool* pool = pool_for(c, rows, in, out);
  repack_x(pool, x, rows, in, c.scratch);
  const Gemm g{x, rows, in, out, bias, y, c.scratch};
  parallel_for(pool, g.column_tiles(), [&](int64_t begin, int64_t end, int) {
    for (int64_t ct = begin; ct < end; ++ct) column_tile(g, ct, packed + ct * kTilePanels * in * kLinearPanel);
  });
}

void linear_quantized(const ExecContext& c, const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias,
                      float* y) {
  ThreadPool* pool = pool_for(c, rows, in, out);
  float* const panels = c.scratch + repack_x(pool, x, rows, in, c.scratch);
  const Gemm g{x, rows, in, out, bias, y, c.scratch};
  parallel_for(pool, g.column_tiles(), [&](int64_t begin, int64_t end, int t) {
    quantized_column_tiles(g, q, begin, end, panels + t * quantized_panel_scratch_floats(in));
  });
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

void pack_quantized_linear(const uint8_t* payload, const float* scale, int64_t out, int64_t in, int bits, int64_t group, uint8_t* codes,
                           float* scales) {
  const int64_t groups = in / group;
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    for (int64_t c = 0; c < kLinearPanel; ++c) {
      const int64_t o = first + c;
      if (scales != nullptr) {
        for (int64_t g = 0; g < groups; ++g) scales[(first / kLinearPanel * groups + g) * kLinearPanel + c] = o < out ? scale[o * groups + g] : 0.0f;
      }
      if (codes == nullptr) continue;
      for (int64_t k = 0; k < in; ++k) {
        const int64_t at = (first * in + k * kLinearPanel + c);  // the code's index in panel order
        if (bits == 8) {
          codes[at] = o < out ? payload[o * in + k] : 0;
          continue;
        }
        const uint8_t byte = o < out ? payload[(o * in + k) / 2] : 0;
        const auto nibble = static_cast<uint8_t>(k % 2 == 0 ? byte & 0xf : byte >> 4);
        uint8_t& dst = codes[at / 2];
        dst = c % 2 == 0 ? static_cast<uint8_t>((dst & 0xf0) | nibble) : static_cast<uint8_t>((dst & 0x0f) | (nibble << 4));
      }
    }
  }
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y) {
  if (w.bf16 != nullptr) return reference::linear_bf16(x, rows, in, w.bf16, out, bias, y, 0, out);  // no scratch: the portable bf16 path
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast::linear_quantized(x, rows, in, w.quantized, out, bias, y);
  fast::linear_packed(x, rows, in, w.packed, out, bias, y);
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y,
            const ExecContext& context) {
  if (w.bf16 != nullptr) return fast::linear_bf16(context, mode, x, rows, in, w.bf16, out, bias, y);
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast::linear_quantized(context, x, rows, in, w.quantized, out, bias, y);
  fast::linear_packed(context, x, rows, in, w.packed, out, bias, y);
}

}  // namespace loopvla::kernels
