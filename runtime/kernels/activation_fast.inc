// The fast activations: silu as x / (1 + e^-x) with fast_math's exponential, one loop the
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

}  // namespace activation_fast
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
