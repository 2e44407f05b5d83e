// Portable bf16 arithmetic that reproduces the AVX512-BF16 instructions bit for bit (measured by the
// GEMM prototype's bf16_probe on 8M cases, and as Intel's SDM pseudocode describes them):
//   VDPBF16PS, per lane: acc = acc + a[2i+1] * b[2i+1] (rounded to f32, nearest-even), then
//   acc = acc + a[2i] * b[2i] (rounded again); denormal inputs read as zero, denormal results
//   flushed, MXCSR ignored. A bf16 x bf16 product is exact in f32, so each step is exactly one fma.
//   VCVTNEPS2BF16: nearest-even, denormals to signed zero, NaN quieted.
// (runtime/dtype.h's f32_to_bf16 keeps denormals: it is the file format's conversion, not this one;
// the GEMM flushes denormal weights anyway, so packing either gives the same products.)
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

// An unnamed namespace: this header is included by ISA-specific and portable files alike, and
// each must keep its own copy (an inline function with external linkage could be merged across
// them by the linker, letting AVX-512 code leak into the portable path).
namespace loopvla::kernels::bf16 {
namespace {

inline float from_bits(uint32_t u) {
  float x;
  std::memcpy(&x, &u, sizeof x);
  return x;
}
inline uint32_t to_bits(float x) {
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  return u;
}

// f32 -> bf16 as VCVTNEPS2BF16 does it.
inline uint16_t from_float(float x) {
  const uint32_t u = to_bits(x);
  if ((u & 0x7f800000u) == 0) return static_cast<uint16_t>((u >> 16) & 0x8000u);         // zero or denormal: signed zero
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40u);  // NaN: quiet
  const uint32_t rounded = u + 0x7fffu + ((u >> 16) & 1u);                               // nearest, ties to even (inf stays inf)
  return static_cast<uint16_t>(rounded >> 16);
}

inline float to_float(uint16_t h) { return from_bits(static_cast<uint32_t>(h) << 16); }

// The instruction's view of an input or result: denormals are zero.
inline float flush_denormal(float x) { return std::fpclassify(x) == FP_SUBNORMAL ? std::copysign(0.0f, x) : x; }

// One lane of VDPBF16PS: acc + a.hi * b.hi, then + a.lo * b.lo; a and b hold two bf16 each (lo =
// the even k).
inline float dot2(float acc, uint32_t a, uint32_t b) {
  const float a_lo = flush_denormal(to_float(static_cast<uint16_t>(a))), a_hi = flush_denormal(to_float(static_cast<uint16_t>(a >> 16)));
  const float b_lo = flush_denormal(to_float(static_cast<uint16_t>(b))), b_hi = flush_denormal(to_float(static_cast<uint16_t>(b >> 16)));
  acc = flush_denormal(std::fma(a_hi, b_hi, flush_denormal(acc)));
  return flush_denormal(std::fma(a_lo, b_lo, acc));
}

}  // namespace
}  // namespace loopvla::kernels::bf16
