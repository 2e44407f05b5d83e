// One ISA path's fast kernels: the ISA-dependent sources compiled inside the namespace the
// including file names (LOOPVLA_ISA_NAMESPACE), for the ISA its compile options give
// (runtime/sources.cmake), and the table runtime/kernels/isa.cpp dispatches through.
#include "runtime/kernels/activation_fast.inc"
#include "runtime/kernels/attention_fast.inc"
#include "runtime/kernels/gemm_bf16.inc"
#include "runtime/kernels/gemm_f32.inc"
#include "runtime/kernels/gemm_int8.inc"

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {

const IsaKernels kTable = {
    LOOPVLA_ISA_ENUM,
    f32::linear_packed<float>,
    f32::linear_packed_threaded<float>,
    f32::linear_packed<uint16_t>,
    f32::linear_packed_threaded<uint16_t>,
    int8_gemm::linear_int8,
    int8_gemm::linear_int8_threaded,
    bf16_gemm::linear_bf16,
    bf16_gemm::kUsesAvx512,
    attention_fast::attention_heads,
    int8_gemm::quantize_row,
    activation_fast::silu,
    activation_fast::gelu_tanh,
    activation_fast::gelu,
};

}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
