// The portable path's fast kernels: the x86-64 baseline (SSE2), and every path on other architectures (compile options in runtime/sources.cmake).
#define LOOPVLA_ISA_NAMESPACE isa_portable
#define LOOPVLA_ISA_ENUM Isa::kPortable
#include "runtime/kernels/isa_table.inc"
