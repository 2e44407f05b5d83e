// The two implementations behind each dispatched kernel of runtime/kernels.h.
#pragma once

#include "runtime/kernels.h"

namespace loopvla::kernels {

namespace reference {
void linear(const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y);
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out);
}  // namespace reference

namespace fast {
void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y);
void linear_quantized(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y);
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch);
}  // namespace fast

}  // namespace loopvla::kernels
