// The two implementations behind each dispatched kernel of runtime/kernels.h.
#pragma once

#include "runtime/kernels.h"

namespace loopvla::kernels {

namespace reference {
void linear(const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y);
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out);
// Output columns [col_begin, col_end) of the bf16 GEMM (kernels.h), portable, one element at a time.
void linear_bf16(const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out, const float* bias, float* y, int64_t col_begin,
                 int64_t col_end);
}  // namespace reference

namespace fast {
void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y);
void linear_quantized(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y);
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch);
// Threaded (runtime/exec_context.h): x repacked into the context's scratch, columns split.
void linear_packed(const ExecContext& c, const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y);
void linear_quantized(const ExecContext& c, const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias,
                      float* y);
// AVX512-BF16 where built for it and mode is kFast, else the portable path (the same bits).
void linear_bf16(const ExecContext& c, Mode mode, const float* x, int64_t rows, int64_t in, const uint16_t* packed, int64_t out,
                 const float* bias, float* y);
}  // namespace fast

}  // namespace loopvla::kernels
