// Run-time ISA dispatch: which of the paths compiled into this binary (isa_*.cpp) the kernels run
// on. CPUID is asked once (GCC's __builtin_cpu_supports, which also checks that the OS saves the
// AVX / AVX-512 registers); LOOPVLA_ISA is read once; set_isa overrides both for the process.
// Compiled portably: nothing here may need more than the baseline ISA.
#include <atomic>
#include <cstdlib>
#include <string>

#include "runtime/error.h"
#include "runtime/kernels/internal.h"

namespace loopvla::kernels {
namespace {

bool cpu_has(Isa isa) {
#if (defined(__x86_64__) || defined(__i386__)) && defined(__GNUC__)
  __builtin_cpu_init();
  const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  const bool avx512 = avx2 && __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
                      __builtin_cpu_supports("avx512vl");
  switch (isa) {
    case Isa::kPortable: return true;
    case Isa::kAvx2: return avx2;
    case Isa::kAvx512: return avx512;
    case Isa::kAvx512Bf16: return avx512 && __builtin_cpu_supports("avx512bf16") && __builtin_cpu_supports("avx512vnni");
  }
  return false;
#else
  return isa == Isa::kPortable;
#endif
}

std::string supported_list() {
  std::string out;
  for (Isa isa : kAllIsas) {
    if (isa_supported(isa)) out += (out.empty() ? "" : ", ") + std::string(isa_name(isa));
  }
  return out;
}

// LOOPVLA_ISA's path, else the best; decided on first use (an invalid value throws each time asked).
Isa environment_isa() {
  static const Isa chosen = [] {
    const char* value = std::getenv("LOOPVLA_ISA");
    if (value == nullptr || *value == '\0') return best_isa();
    Isa isa;
    try {
      isa = parse_isa(value);
    } catch (const InputError& e) {
      throw InputError(std::string("LOOPVLA_ISA: ") + e.what());
    }
    if (!isa_supported(isa)) {
      throw InputError(std::string("LOOPVLA_ISA=") + value + ": this CPU lacks that ISA path (it supports: " + supported_list() + ")");
    }
    return isa;
  }();
  return chosen;
}

std::atomic<int> forced_isa{-1};  // set_isa's path, -1: none

const IsaKernels& table_for(Isa isa) {
  switch (isa) {
    case Isa::kAvx2: return isa_avx2::kTable;
    case Isa::kAvx512: return isa_avx512::kTable;
    case Isa::kAvx512Bf16: return isa_avx512bf16::kTable;
    case Isa::kPortable: break;
  }
  return isa_portable::kTable;
}

}  // namespace

const char* isa_name(Isa isa) {
  switch (isa) {
    case Isa::kPortable: return "portable";
    case Isa::kAvx2: return "avx2";
    case Isa::kAvx512: return "avx512";
    case Isa::kAvx512Bf16: return "avx512bf16";
  }
  return "?";
}

Isa parse_isa(const std::string& name) {
  for (Isa isa : kAllIsas) {
    if (name == isa_name(isa)) return isa;
  }
  throw InputError("unknown ISA path '" + name + "' (expected portable, avx2, avx512 or avx512bf16)");
}

bool isa_supported(Isa isa) {
  static const bool supported[] = {cpu_has(Isa::kPortable), cpu_has(Isa::kAvx2), cpu_has(Isa::kAvx512), cpu_has(Isa::kAvx512Bf16)};
  return supported[static_cast<int>(isa)];
}

Isa best_isa() {
  Isa best = Isa::kPortable;
  for (Isa isa : kAllIsas) {
    if (isa_supported(isa)) best = isa;
  }
  return best;
}

Isa active_isa() {
  const int forced = forced_isa.load(std::memory_order_relaxed);
  return forced >= 0 ? static_cast<Isa>(forced) : environment_isa();
}

void set_isa(Isa isa) {
  if (!isa_supported(isa)) {
    throw InputError(std::string("ISA path ") + isa_name(isa) + ": this CPU lacks it (it supports: " + supported_list() + ")");
  }
  forced_isa.store(static_cast<int>(isa), std::memory_order_relaxed);
}

const IsaKernels& fast_kernels() { return table_for(active_isa()); }

bool bf16_gemm_uses_avx512() { return fast_kernels().bf16_uses_avx512; }

}  // namespace loopvla::kernels
