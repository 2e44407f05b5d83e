// The implementations behind the dispatched kernels of runtime/kernels.h: the scalar reference
// (reference.cpp, bf16.cpp) and one table of fast kernels per ISA path (isa_*.cpp, each the same
// sources compiled for its ISA, runtime/kernels/isa_table.inc).
#pragma once

#include "runtime/kernels.h"

namespace loopvla::kernels {

namespace reference {
void linear(const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y);
// linear over pack_bf16_linear_weights' layout (the weights widened to f32): the same bits as
// linear over those values row-major.
void linear_packed_bf16_values(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y);
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out);
// x / (1 + e^-x), 0.5 x (1 + tanh(sqrt(2 / pi) (x + 0.044715 x^3))) and 0.5 x erfc(-x / sqrt 2)
// in double precision, rounded once (the oracles of the fast paths' silu, gelu_tanh and gelu).
void silu(const float* x, float* y, int64_t n);
void gelu_tanh(const float* x, float* y, int64_t n);
void gelu(const float* x, float* y, int64_t n);
// Output columns [col_begin, col_end) of the bf16 GEMM (kernels.h), portable, one element at a time.
void linear_bf16(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y, int64_t col_begin,
                 int64_t col_end);
}  // namespace reference

// One ISA path's fast kernels (signatures as the entry points in kernels.h that call them).
struct IsaKernels {
  Isa isa;
  void (*linear_packed)(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y);
  void (*linear_packed_threaded)(const ExecContext& c, const float* x, int64_t rows, int64_t in, const float* packed, int64_t out,
                                 const float* bias, float* y);
  // The same GEMM over bf16 bits in the bf16 GEMM's layout (pack_bf16_linear_weights), widened as loaded.
  void (*linear_packed_bf16_values)(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y);
  void (*linear_packed_bf16_values_threaded)(const ExecContext& c, const float* x, int64_t rows, int64_t in, const uint16_t* packed,
                                             int64_t out, const float* bias, float* y);
  void (*linear_int8)(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y);
  void (*linear_int8_threaded)(const ExecContext& c, const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out,
                               const float* bias, float* y);
  // kFast: this path's bf16 GEMM; kReference: the portable one (the same bits), threaded alike.
  void (*linear_bf16)(const ExecContext& c, Mode mode, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out,
                      const float* bias, float* y);
  bool bf16_uses_avx512;
  // Query heads [h_begin, h_end) of the fast attention; scratch: attention_scratch_floats.
  void (*attention_heads)(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads, int64_t kv_heads,
                          int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch,
                          int64_t h_begin, int64_t h_end);
  void (*quantize_activation_row)(const float* x, int64_t in, uint8_t* q, float* scale, int32_t* zero);
  void (*silu)(const float* x, float* y, int64_t n);
  void (*gelu_tanh)(const float* x, float* y, int64_t n);
  void (*gelu)(const float* x, float* y, int64_t n);
};

// The table of the active path (active_isa()).
const IsaKernels& fast_kernels();

// Each path's table (isa_portable.cpp, isa_avx2.cpp, isa_avx512.cpp, isa_avx512bf16.cpp); on a
// build for another architecture the x86 ones are the portable table.
namespace isa_portable { extern const IsaKernels kTable; }
namespace isa_avx2 { extern const IsaKernels kTable; }
namespace isa_avx512 { extern const IsaKernels kTable; }
namespace isa_avx512bf16 { extern const IsaKernels kTable; }

}  // namespace loopvla::kernels
