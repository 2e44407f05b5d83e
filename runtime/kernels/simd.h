// The vector type the fast kernels compute with: GCC/Clang vector extensions, mapped onto the ISA
// the including file is built for (AVX-512: 16 lanes; else 8, AVX2/FMA or SSE pairs). Only files
// compiled with the ISA kernel options (runtime/sources.cmake) include it.
#pragma once

#include <cstring>

namespace loopvla::kernels::fast {

#if defined(__AVX512F__)
constexpr int kLanes = 16;
#else
constexpr int kLanes = 8;
#endif
using Vec = float __attribute__((vector_size(kLanes * sizeof(float))));

inline Vec load(const float* p) {
  Vec v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace loopvla::kernels::fast
