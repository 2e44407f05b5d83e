// The single-threaded f32 linear kernel before issue 13 (bench/legacy_linear.cpp): bench_gemm's baseline.
#pragma once

#include <cstdint>

namespace legacy {
void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y);
}  // namespace legacy
