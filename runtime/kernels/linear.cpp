// The fast GEMM: a register-tiled product over weights packed once (pack_linear_weights: panels of
// kLinearPanel outputs, k-major) so the inner loop is a broadcast-multiply-add over contiguous
// weight rows; quantized weights are dequantized a block of panels at a time into the same layout.
// Written with vector extensions (runtime/kernels/simd.h) for the ISA this file is built for. It
// never allocates: generated runtimes call it inside a step that must not touch the heap, and the
// interpreter calls the very same function, which is what makes the two bit-identical.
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

// As linear_packed, each block of panels first dequantized into the caller's panel scratch (one
// block: in x 64 floats, L2-sized at these widths); the tile then runs on it unchanged.
void linear_quantized(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y) {
  static_assert(kTilePanels <= kQuantizedPanelBlock, "the panel scratch holds one block of panels");
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  int64_t p = 0;
  for (; p + kTilePanels <= panels; p += kTilePanels) {
    const int64_t first = p * kLinearPanel;
    dequantize_panels(q, in, p, kTilePanels, q.panel_scratch);
    panel_block<kTilePanels>(x, rows, in, q.panel_scratch, out - first, bias ? bias + first : nullptr, y + first, out);
  }
  for (; p < panels; ++p) {
    const int64_t first = p * kLinearPanel;
    dequantize_panels(q, in, p, 1, q.panel_scratch);
    panel_block<1>(x, rows, in, q.panel_scratch, out - first, bias ? bias + first : nullptr, y + first, out);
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
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast::linear_quantized(x, rows, in, w.quantized, out, bias, y);
  fast::linear_packed(x, rows, in, w.packed, out, bias, y);
}

}  // namespace loopvla::kernels
