// The avx512bf16 path's fast kernels: AVX-512 + AVX512-BF16 + AVX512-VNNI (compile options in runtime/sources.cmake).
// (Built without those options on another architecture, where isa_supported says no.)
#define LOOPVLA_ISA_NAMESPACE isa_avx512bf16
#define LOOPVLA_ISA_ENUM Isa::kAvx512Bf16
#include "runtime/kernels/isa_table.inc"
