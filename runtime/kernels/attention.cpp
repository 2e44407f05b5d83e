// The attention entry points: the reference, or the active ISA path's fast attention
// (attention_fast.inc), its query heads split between threads.
#include "runtime/kernels/internal.h"

namespace loopvla::kernels {

void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch) {
  if (mode == Mode::kReference) {
    return reference::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
  }
  fast_kernels().attention_heads(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out, scratch, 0, q_heads);
}

// Query heads split between threads, each with its own scratch: the same rows the single-threaded
// call computes, by the same function.
void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out,
               const ExecContext& context) {
  if (mode == Mode::kReference) {
    return reference::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
  }
  const int64_t per_thread = attention_scratch_floats(kv_len, head_dim);
  ThreadPool* pool = q_len * kv_len * q_heads * head_dim >= (int64_t{1} << 16) ? context.pool : nullptr;
  const IsaKernels& fast = fast_kernels();
  parallel_for(pool, q_heads, [&](int64_t begin, int64_t end, int t) {
    fast.attention_heads(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out, context.scratch + t * per_thread, begin, end);
  });
}

}  // namespace loopvla::kernels
