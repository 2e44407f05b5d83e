// The avx2 path's fast kernels: AVX2 + FMA (compile options in runtime/sources.cmake).
// (Built without those options on another architecture, where isa_supported says no.)
#define LOOPVLA_ISA_NAMESPACE isa_avx2
#define LOOPVLA_ISA_ENUM Isa::kAvx2
#include "runtime/kernels/isa_table.inc"
