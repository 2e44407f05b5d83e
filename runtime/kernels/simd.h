// The vector type the fast kernels compute with: GCC/Clang vector extensions, mapped onto the ISA
// the including translation unit is built for (AVX-512: 16 lanes; AVX2/FMA: 8; SSE on the
// portable path: 4). Only the ISA paths' translation units (isa_*.cpp) include it.
#pragma once

#include <cstring>

// An unnamed namespace: every ISA path's translation unit keeps its own copy (the avx512 and
// avx512bf16 paths both have 16-lane vectors; a shared inline function could be merged by the
// linker, letting one path's instructions into another).
namespace loopvla::kernels::simd {
namespace {

#if defined(__AVX512F__)
constexpr int kLanes = 16;
#elif defined(__AVX__)
constexpr int kLanes = 8;
#else
constexpr int kLanes = 4;  // SSE: wider generic vectors would change the (internal) calling convention
#endif
using Vec = float __attribute__((vector_size(kLanes * sizeof(float))));

inline Vec load(const float* p) {
  Vec v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

}  // namespace
}  // namespace loopvla::kernels::simd
