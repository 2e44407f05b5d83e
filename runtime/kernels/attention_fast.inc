// The fast attention: per kv head the keys transposed once, scores accumulated in registers, masks
// as plain loops, a branch-free exponential and the value rows accumulated in registers. Written
// with vector extensions (runtime/kernels/simd.h) for the ISA path this is compiled for (included
// by isa_table.inc inside the path's namespace); it never allocates (the caller's scratch holds
// one row of scores and one head's transposed keys). Bits: every chain (a score over d, a value
// column over keys, the softmax total) runs in the same order on every path, and the scalar tails
// spell their fused multiply-adds out (madd), so the paths with FMA (avx2, avx512, avx512bf16)
// agree bit for bit; portable rounds products separately.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "runtime/kernels/internal.h"
#include "runtime/kernels/simd.h"

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace attention_fast {

using simd::kLanes;
using simd::load;
using simd::Vec;

// a * b + c: fused where the path has FMA, spelled out so the compiler's contraction choices
// (which differ between a loop's vector body and its scalar epilogue) cannot change the bits.
inline float madd(float a, float b, float c) {
#if defined(__FMA__)
  return std::fma(a, b, c);
#else
  return a * b + c;
#endif
}

// scores[j] = sum over d of q[d] kt[d, j] for j < count (kt: keys transposed, [head_dim, kv_len]),
// blocks of 4 vectors of keys accumulated in registers. A score's bits do not depend on `count`:
// the vector body and the scalar tail both fuse each multiply-add (madd).
void key_scores(const float* q, const float* kt, int64_t kv_len, int64_t count, int64_t head_dim, float* scores) {
  int64_t j = 0;
  for (; j + 4 * kLanes <= count; j += 4 * kLanes) {
    Vec acc[4] = {};
    for (int64_t d = 0; d < head_dim; ++d) {
      const float qd = q[d];
      for (int b = 0; b < 4; ++b) acc[b] += qd * load(kt + d * kv_len + j + b * kLanes);
    }
    std::memcpy(scores + j, acc, sizeof acc);
  }
  for (; j < count; ++j) {
    float sum = 0;
    for (int64_t d = 0; d < head_dim; ++d) sum = madd(q[d], kt[d * kv_len + j], sum);
    scores[j] = sum;
  }
}

// Keys query t may see form a prefix [0, n) under a causal mask (and all of them unmasked); the
// structured mask lets sufficiency tokens see later ones, so it has no prefix: kv_len. Masked keys
// only ever contribute exact zeros, so skipping them changes no bit.
int64_t visible_prefix(const AttentionMask& mask, int64_t t, int64_t kv_len) {
  return mask.kind == MaskKind::kCausal ? std::min(kv_len, t + 1) : kv_len;
}

// e^x for x <= 0 (softmax after the max shift), branch-free so loops over it vectorize: x = n ln2 + r
// with |r| <= ln2 / 2, e^r by a degree-6 polynomial (Taylor, within 2 float ulps on that range),
// times 2^n built in the exponent bits. Below -87 the result is 2^-126 (e^x is below float's
// normal range there); NaN stays NaN (an overflowed score must not turn into a weight).
inline float exp_approx(float input) {
  const float x = input > -87.0f ? input : -87.0f;  // NaN takes the clamp, then is restored below
  const float n = std::nearbyint(x * 1.44269504088896341f);
  const float r = madd(-n, 1.428606765330187e-06f, madd(-n, 0.693145751953125f, x));  // x - n ln2, ln2 in two parts
  float p = 1.0f / 720.0f;
  p = madd(p, r, 1.0f / 120.0f);
  p = madd(p, r, 1.0f / 24.0f);
  p = madd(p, r, 1.0f / 6.0f);
  p = madd(p, r, 0.5f);
  p = madd(p, r, 1.0f);
  p = madd(p, r, 1.0f);
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return input == input ? p * scale : input;
}

// scores[j] *= scale where query t may see key j, else -inf (the mask's cases as plain loops, so
// the common ones vectorize).
void apply_mask(const AttentionMask& mask, int64_t t, int64_t kv_len, float scale, float* scores) {
  constexpr float kMasked = -std::numeric_limits<float>::infinity();
  if (mask.kind == MaskKind::kStructured) {
    for (int64_t j = 0; j < kv_len; ++j) scores[j] = mask_allows(mask, t, j) ? scores[j] * scale : kMasked;
    return;
  }
  const int64_t visible = mask.kind == MaskKind::kCausal ? std::min(kv_len, t + 1) : kv_len;
  for (int64_t j = 0; j < visible; ++j) scores[j] *= scale;
  for (int64_t j = visible; j < kv_len; ++j) scores[j] = kMasked;
}

// out[v_dim] = inv_total * sum over j of p[j] v[j * v_stride ..]: in registers when the row fits
// eight vectors, keys with p = 0 (masked) skipped.
void weighted_values(const float* p, const float* v, int64_t v_stride, int64_t kv_len, int64_t v_dim, float inv_total, float* out) {
  constexpr int kMaxVecs = 8;
  if (v_dim % kLanes == 0 && v_dim <= kMaxVecs * kLanes) {
    const int64_t vecs = v_dim / kLanes;
    Vec acc[kMaxVecs] = {};
    for (int64_t j = 0; j < kv_len; ++j) {
      if (p[j] == 0.0f) continue;
      const float* vj = v + j * v_stride;
      for (int64_t b = 0; b < vecs; ++b) acc[b] += p[j] * load(vj + b * kLanes);
    }
    for (int64_t b = 0; b < vecs; ++b) {
      const Vec scaled = acc[b] * inv_total;
      std::memcpy(out + b * kLanes, &scaled, sizeof scaled);
    }
    return;
  }
  std::fill(out, out + v_dim, 0.0f);
  for (int64_t j = 0; j < kv_len; ++j) {
    if (p[j] == 0.0f) continue;
    for (int64_t d = 0; d < v_dim; ++d) out[d] = madd(p[j], v[j * v_stride + d], out[d]);
  }
  for (int64_t d = 0; d < v_dim; ++d) out[d] *= inv_total;
}

// Query heads [h_begin, h_end): each kv head's keys transposed once when its first query head comes
// (kt[d, j]), so a query's scores are broadcast-multiply-adds over contiguous key vectors (score_j
// = sequential sum over d of q_d k_jd); then a max-shifted softmax and the value rows accumulated.
// A (head, query) row's bits do not depend on which heads are computed together.
void attention_heads(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads, int64_t kv_heads,
                     int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch, int64_t h_begin,
                     int64_t h_end) {
  const int64_t group = q_heads / kv_heads;
  float* const scores = scratch;
  float* const kt = scratch + kv_len;
  int64_t transposed = -1;  // the kv head whose keys kt holds
  for (int64_t h = h_begin; h < h_end; ++h) {
    const int64_t kvh = h / group;
    if (kvh != transposed) {
      for (int64_t j = 0; j < kv_len; ++j) {
        const float* kj = k + (j * kv_heads + kvh) * head_dim;
        for (int64_t d = 0; d < head_dim; ++d) kt[d * kv_len + j] = kj[d];
      }
      transposed = kvh;
    }
    for (int64_t t = 0; t < q_len; ++t) {
      const float* qt = q + (t * q_heads + h) * head_dim;
      const int64_t keys = visible_prefix(mask, t, kv_len);
      key_scores(qt, kt, kv_len, keys, head_dim, scores);
      apply_mask(mask, t, keys, scale, scores);
      float max_score = -std::numeric_limits<float>::infinity();
      for (int64_t j = 0; j < keys; ++j) max_score = std::max(max_score, scores[j]);
      float total = 0;
      for (int64_t j = 0; j < keys; ++j) {
        scores[j] = scores[j] == -std::numeric_limits<float>::infinity() ? 0.0f : exp_approx(scores[j] - max_score);
        total += scores[j];
      }
      weighted_values(scores, v + kvh * v_dim, kv_heads * v_dim, keys, v_dim, 1.0f / total, out + (t * q_heads + h) * v_dim);
    }
  }
}

}  // namespace attention_fast
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
