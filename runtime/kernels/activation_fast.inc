// The fast activations: silu as x / (1 + e^-x) and gelu_tanh as x / (1 + e^-2u) (the same
// function as 0.5 x (1 + tanh u), u = sqrt(2 / pi) (x + 0.044715 x^3)), with fast_math's exponential: one loop the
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

}  // namespace activation_fast
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
