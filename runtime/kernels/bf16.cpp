// bf16 weight packing and the portable bf16 GEMM: the oracle for the AVX512-BF16 path
// (runtime/kernels/linear_bf16.cpp) and the path itself where the ISA lacks the instructions. It
// computes the same chain per output as VDPBF16PS (bf16_math.h), so the two agree bit for bit.
// Compiled portably (std::fma is exact everywhere, a libm call where the ISA has no FMA).
#include <algorithm>
#include <cstring>

#include "runtime/kernels/bf16_math.h"
#include "runtime/kernels/internal.h"

namespace loopvla::kernels {
namespace {

// packed[((panel * pairs + p) * 32 + c) * 2 + j] = value(o, k) for o = panel * 32 + c, k = 2p + j,
// zero past `out` and past `in`.
template <class Value>
void pack_pairs(int64_t out, int64_t in, uint16_t* packed, Value value) {
  const int64_t pairs = bf16_pairs(in);
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    uint16_t* panel = packed + first * pairs * 2;
    for (int64_t p = 0; p < pairs; ++p) {
      for (int64_t c = 0; c < kLinearPanel; ++c) {
        for (int64_t j = 0; j < 2; ++j) {
          const int64_t k = 2 * p + j;
          panel[(p * kLinearPanel + c) * 2 + j] = first + c < out && k < in ? value(first + c, k) : uint16_t{0};
        }
      }
    }
  }
}

}  // namespace

void pack_bf16_linear_weights(const float* w, int64_t out, int64_t in, uint16_t* packed) {
  pack_pairs(out, in, packed, [&](int64_t o, int64_t k) { return bf16::from_float(w[o * in + k]); });
}

// pack_pairs' layout in blocks of kBlock pairs: each row's run of the block is read sequentially
// while the block's outputs (8 KiB) stay in L1 (pair by pair, 32 rows at once, it read columns).
void pack_bf16_linear_weights(const uint16_t* w, int64_t out, int64_t in, uint16_t* packed) {
  constexpr int64_t kBlock = 64;
  const int64_t pairs = bf16_pairs(in);
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    uint16_t* panel = packed + first * pairs * 2;
    for (int64_t p0 = 0; p0 < pairs; p0 += kBlock) {
      const int64_t p1 = std::min(pairs, p0 + kBlock);
      for (int64_t c = 0; c < kLinearPanel; ++c) {
        const uint16_t* row = first + c < out ? w + (first + c) * in : nullptr;
        const int64_t whole = row != nullptr ? std::min(p1, in / 2) : p0;  // pairs with both weights in the row
        for (int64_t p = p0; p < whole; ++p) std::memcpy(panel + (p * kLinearPanel + c) * 2, row + 2 * p, 2 * sizeof(uint16_t));
        for (int64_t k = 2 * whole; k < 2 * p1; ++k) panel[(k / 2 * kLinearPanel + c) * 2 + k % 2] = row != nullptr && k < in ? row[k] : uint16_t{0};
      }
    }
  }
}

namespace reference {

void linear_bf16(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y, int64_t col_begin,
                 int64_t col_end) {
  const int64_t pairs = bf16_pairs(in);
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * in;
    for (int64_t o = col_begin; o < std::min(col_end, out); ++o) {
      const uint16_t* panel = packed + o / kLinearPanel * pairs * kLinearPanel * 2;
      const int64_t c = o % kLinearPanel;
      float acc = 0.0f;
      for (int64_t p = 0; p < pairs; ++p) {
        const uint32_t lo = bf16::from_float(xr[2 * p]), hi = 2 * p + 1 < in ? bf16::from_float(xr[2 * p + 1]) : 0u;
        const uint32_t wp = panel[(p * kLinearPanel + c) * 2] | static_cast<uint32_t>(panel[(p * kLinearPanel + c) * 2 + 1]) << 16;
        acc = bf16::dot2(acc, lo | hi << 16, wp);
      }
      y[r * out + o] = bias != nullptr ? acc + bias[o] : acc;
    }
  }
}

}  // namespace reference
}  // namespace loopvla::kernels
