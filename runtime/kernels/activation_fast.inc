// The fast activations: silu as x / (1 + e^-x), gelu_tanh as x / (1 + e^-2u) (the same function
// as 0.5 x (1 + tanh u), u = sqrt(2 / pi) (x + 0.044715 x^3)) and gelu through erfc, with
// fast_math's exponential: one loop the
// compiler vectorizes for the ISA path this is compiled for (included by isa_table.inc inside the
// path's namespace). Every element is the same sequence of operations, so the bits depend neither
// on n nor on how a caller splits the elements between threads; the FMA paths agree bit for bit.
#include <cstdint>

#include "runtime/kernels/fast_math.h"

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace activation_fast {

void silu(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] / (1.0f + fast_math::exp_approx(-x[i]));
}

void gelu_tanh(const float* x, float* y, int64_t n) {
  constexpr float kTwoSqrt2OverPi = 1.5957691216057308f;  // 2 sqrt(2 / pi)
  for (int64_t i = 0; i < n; ++i) {
    const float v = x[i];
    const float two_u = kTwoSqrt2OverPi * fast_math::madd(0.044715f * v, v * v, v);
    y[i] = v / (1.0f + fast_math::exp_approx(-two_u));
  }
}

// gelu as 0.5 x erfc(-x / sqrt 2), erfc(z) for z >= 0 as t e^(-z^2 + P(t)), t = 1 / (1 + z / 2)
// (the Chebyshev fit of Numerical Recipes' erfcc, fractional error below 1.2e-7) and 2 - that for
// z < 0: no 1 + erf cancellation for negative x, and one vectorizable loop where libm's erff was
// a call per element (the DeepStack mergers' activation).
void gelu(const float* x, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) {
    const float v = x[i];
    const float w = -0.70710678118654752f * v, z = w < 0.0f ? -w : w;
    const float t = 1.0f / fast_math::madd(0.5f, z, 1.0f);
    float p = 0.17087277f;
    p = fast_math::madd(p, t, -0.82215223f);
    p = fast_math::madd(p, t, 1.48851587f);
    p = fast_math::madd(p, t, -1.13520398f);
    p = fast_math::madd(p, t, 0.27886807f);
    p = fast_math::madd(p, t, -0.18628806f);
    p = fast_math::madd(p, t, 0.09678418f);
    p = fast_math::madd(p, t, 0.37409196f);
    p = fast_math::madd(p, t, 1.00002368f);
    p = fast_math::madd(p, t, -1.26551223f);
    const float tail = t * fast_math::exp_approx(fast_math::madd(-z, z, p));  // erfc(z)
    y[i] = 0.5f * v * (w < 0.0f ? 2.0f - tail : tail);
  }
}

}  // namespace activation_fast
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
