#include "runtime/vision_kernels.h"

namespace loopvla::kernels {

// One frame's patches see each other and nothing else: the decoder kernel on each run of rows.
void segment_attention(Mode mode, const float* q, const float* k, const float* v, int64_t heads, int64_t dim, float scale,
                       std::span<const int64_t> segments, float* out, const ExecContext& context) {
  const AttentionMask none{MaskKind::kNone};
  int64_t row = 0;
  for (int64_t len : segments) {
    const int64_t at = row * heads * dim;
    attention(mode, q + at, k + at, v + at, len, len, heads, heads, dim, dim, scale, none, out + at, context);
    row += len;
  }
}

}  // namespace loopvla::kernels
