// The avx512 path's fast kernels: AVX-512 F/BW/DQ/VL (compile options in runtime/sources.cmake).
// (Built without those options on another architecture, where isa_supported says no.)
#define LOOPVLA_ISA_NAMESPACE isa_avx512
#define LOOPVLA_ISA_ENUM Isa::kAvx512
#include "runtime/kernels/isa_table.inc"
