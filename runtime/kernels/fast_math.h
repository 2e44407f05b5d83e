// Scalar math the fast kernels share, written so loops over it vectorize and so every path with
// FMA (avx2, avx512, avx512bf16) gives the same bits: multiply-adds spelled out (madd), and an
// exponential of our own rather than libm's (a call per element, which no loop vectorizes). Only
// the ISA paths' translation units include it (through the kernels' .inc files).
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

// An unnamed namespace: every ISA path's translation unit keeps its own copy, compiled for its ISA
// (a shared inline function could be merged by the linker, letting one path's code into another).
namespace loopvla::kernels::fast_math {
namespace {

// a * b + c: fused where the path has FMA, spelled out so the compiler's contraction choices
// (which differ between a loop's vector body and its scalar epilogue) cannot change the bits.
[[gnu::always_inline]] inline float madd(float a, float b, float c) {
#if defined(__FMA__)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

// e^x, branch-free (always inlined: a call per element would keep the callers' loops scalar):
// x = n ln2 + r with |r| <= ln2 / 2, e^r by a degree-6 polynomial (Taylor,
// within 2 float ulps on that range), times 2^n built in the exponent bits. x is clamped to
// [-87, 88] first: below, the result is about 2^-126 (e^x is below float's normal range there);
// above, about 1.6e38 (e^88.7 would overflow; callers divide by 1 + e^x, where the difference
// is lost). NaN stays NaN (an overflowed score must not turn into a weight).
[[gnu::always_inline]] inline float exp_approx(float input) {
  float x = input > -87.0f ? input : -87.0f;  // NaN takes the clamp, then is restored below
  x = x < 88.0f ? x : 88.0f;
  const float n = std::nearbyint(x * 1.44269504088896341f);
  const float r = madd(-n, 1.428606765330187e-06f, madd(-n, 0.693145751953125f, x));  // x - n ln2, ln2 in two parts
  float p = 1.0f / 720.0f;
  p = madd(p, r, 1.0f / 120.0f);
  p = madd(p, r, 1.0f / 24.0f);
  p = madd(p, r, 1.0f / 6.0f);
  p = madd(p, r, 0.5f);
  p = madd(p, r, 1.0f);
  p = madd(p, r, 1.0f);
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return input == input ? p * scale : input;
}

}  // namespace
}  // namespace loopvla::kernels::fast_math
