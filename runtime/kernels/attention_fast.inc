// The fast attention: per kv head the keys transposed once, then blocks of queries: their scores
// accumulated in register tiles, masks as plain loops, a branch-free exponential and the value rows
// accumulated in register tiles. Written
// with vector extensions (runtime/kernels/simd.h) for the ISA path this is compiled for (included
// by isa_table.inc inside the path's namespace); it never allocates (the caller's scratch holds
// one block's rows of scores and one head's transposed keys). Bits: every chain (a score over d, a value
// column over keys, the softmax total) runs in the same order on every path, and the scalar tails
// spell their fused multiply-adds out (madd), so the paths with FMA (avx2, avx512, avx512bf16)
// agree bit for bit; portable rounds products separately.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "runtime/kernels/fast_math.h"
#include "runtime/kernels/internal.h"
#include "runtime/kernels/simd.h"

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace attention_fast {

using fast_math::exp_approx;
using fast_math::madd;
using simd::kLanes;
using simd::load;
using simd::Vec;

// The register tiles: a block of up to kQueryRows queries' scores against kKeyVecs vectors of keys
// (the keys' vectors loaded once per d for all the block's queries), and the same block's outputs
// over kValueVecs vectors of value columns (each value vector loaded once per key for all of the
// block's queries: a head's value rows are read once per block, which at S = 1024 come from L3).
constexpr int kKeyVecs = 2;
constexpr int64_t kKeyTile = kKeyVecs * kLanes;
constexpr int kQueryRows = kLanes == 16 ? 8 : 6;  // 16 (of 32 zmm) / 12 (of 16) accumulators
constexpr int kValueVecs = kLanes == 16 ? 3 : 2;  // 24 / 12 accumulators
static_assert(kKeyTile <= kAttentionKeyBlock && kAttentionKeyBlock % kKeyTile == 0, "keys are padded to kAttentionKeyBlock");
static_assert(kQueryRows <= kAttentionQueryBlock, "the scratch holds kAttentionQueryBlock rows of scores");

// A block of queries of one head: its rows' q vectors, score rows (`stride` apart) and how many
// keys each may see.
struct QueryBlock {
  const float* q[kQueryRows];
  float* scores;
  int64_t stride;
  int64_t keys[kQueryRows];
  int64_t block_keys;  // the longest of them
  int rows;
};

// scores[r][j] = sum over d of q_r[d] kt[d, j] for keys [j0, j0 + kKeyTile) (kt: keys transposed,
// [head_dim][stride], zero-padded). Each score is the chain of fused multiply-adds over d = 0..
// from 0, whichever rows and keys it is computed with.
template <int R>
void score_tile(const QueryBlock& b, const float* kt, int64_t head_dim, int64_t j0) {
  Vec acc[R][kKeyVecs] = {};
  for (int64_t d = 0; d < head_dim; ++d) {
    Vec keys[kKeyVecs];
    for (int v = 0; v < kKeyVecs; ++v) keys[v] = load(kt + d * b.stride + j0 + v * kLanes);
    for (int r = 0; r < R; ++r) {
      const float qd = b.q[r][d];
      for (int v = 0; v < kKeyVecs; ++v) acc[r][v] += qd * keys[v];
    }
  }
  for (int r = 0; r < R; ++r) std::memcpy(b.scores + r * b.stride + j0, acc[r], sizeof acc[r]);
}

// score_tile<R> for the block's row count (1..kQueryRows).
template <int R = kQueryRows>
void score_tile_rows(const QueryBlock& b, const float* kt, int64_t head_dim, int64_t j0) {
  if constexpr (R > 0) {
    if (b.rows == R) return score_tile<R>(b, kt, head_dim, j0);
    score_tile_rows<R - 1>(b, kt, head_dim, j0);
  }
}

// The last action and sufficiency positions of a structured mask's token types (-1: none).
struct MaskBounds {
  int64_t last_action = -1, last_sufficiency = -1;
};

MaskBounds mask_bounds(const AttentionMask& mask, int64_t kv_len) {
  MaskBounds b;
  if (mask.kind != MaskKind::kStructured) return b;
  for (int64_t j = 0; j < kv_len; ++j) {
    if (mask.token_types[j] == kActionToken) b.last_action = j;
    if (mask.token_types[j] == kSufficiencyToken) b.last_sufficiency = j;
  }
  return b;
}

// The keys query t may see lie in a prefix [0, n) (mask_allows): under a causal mask its own
// prefix; under the structured one also the later sufficiency tokens for a sufficiency query and,
// with bidirectional actions, the later action tokens for an action query; all keys unmasked.
// Masked keys inside the prefix, and every key past it, only ever contribute exact zeros (and -inf
// to the max), so computing only the prefix changes no bit.
int64_t visible_prefix(const AttentionMask& mask, const MaskBounds& bounds, int64_t t, int64_t kv_len) {
  if (mask.kind == MaskKind::kNone) return kv_len;
  int64_t end = t + 1;
  if (mask.kind == MaskKind::kStructured) {
    const int64_t type = mask.token_types[t];
    if (type == kSufficiencyToken) end = std::max(end, bounds.last_sufficiency + 1);
    if (type == kActionToken && mask.action_bidirectional) end = std::max(end, bounds.last_action + 1);
  }
  return std::min(end, kv_len);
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

// out_r[c] = inv_total_r * sum over keys j of p_r[j] v[j, c] for the block's R rows and the value
// columns [c0, c0 + V * kLanes): each output the chain of fused multiply-adds over j in order from
// 0 to the block's longest prefix (p = 0 for masked keys and past a row's own prefix: softmax_row
// wrote those zeros, as PyTorch's P V adds them: a non-finite value row at a masked key makes the
// output NaN there as it does in PyTorch, where the reference skips it), then one multiply. No
// test or select per p: each is one broadcast load (with them, five instructions: at head_dim 64
// the FMAs' equal).
template <int R, int V>
void value_tile(const QueryBlock& b, const float* v, int64_t v_stride, int64_t c0, const float* inv_total, float* const* out) {
  Vec acc[R][V] = {};
  for (int64_t j = 0; j < b.block_keys; ++j) {
    Vec values[V];
    for (int i = 0; i < V; ++i) values[i] = load(v + j * v_stride + c0 + i * kLanes);
    for (int r = 0; r < R; ++r) {
      const float p = b.scores[r * b.stride + j];
      for (int i = 0; i < V; ++i) acc[r][i] += p * values[i];
    }
  }
  for (int r = 0; r < R; ++r) {
    for (int i = 0; i < V; ++i) {
      const Vec scaled = acc[r][i] * inv_total[r];
      std::memcpy(out[r] + c0 + i * kLanes, &scaled, sizeof scaled);
    }
  }
}

// value_tile over every column of rows [0, R): whole kValueVecs chunks, then the vectors left.
template <int R, int V = kValueVecs>
void value_columns(const QueryBlock& b, const float* v, int64_t v_stride, int64_t c0, int64_t vecs, const float* inv_total, float* const* out) {
  if constexpr (V > 0) {
    for (; vecs >= V; vecs -= V, c0 += V * kLanes) value_tile<R, V>(b, v, v_stride, c0, inv_total, out);
    value_columns<R, V - 1>(b, v, v_stride, c0, vecs, inv_total, out);
  }
}

// value_columns<R> for the block's row count (1..kQueryRows).
template <int R = kQueryRows>
void value_rows(const QueryBlock& b, const float* v, int64_t v_stride, int64_t vecs, const float* inv_total, float* const* out) {
  if constexpr (R > 0) {
    if (b.rows == R) return value_columns<R>(b, v, v_stride, 0, vecs, inv_total, out);
    value_rows<R - 1>(b, v, v_stride, vecs, inv_total, out);
  }
}

// The block's outputs. v_dim not a whole number of vectors: one row and column at a time, the
// same chains.
void weighted_values(const QueryBlock& b, const float* v, int64_t v_stride, int64_t v_dim, const float* inv_total, float* const* out) {
  if (v_dim % kLanes != 0) {
    for (int r = 0; r < b.rows; ++r) {
      const float* p = b.scores + r * b.stride;
      std::fill(out[r], out[r] + v_dim, 0.0f);
      for (int64_t j = 0; j < b.block_keys; ++j) {
        for (int64_t d = 0; d < v_dim; ++d) out[r][d] = madd(p[j], v[j * v_stride + d], out[r][d]);
      }
      for (int64_t d = 0; d < v_dim; ++d) out[r][d] *= inv_total[r];
    }
    return;
  }
  value_rows(b, v, v_stride, v_dim / kLanes, inv_total, out);
}

// Reductions over a score row in kReductionLanes interleaved partials (element j in lane j mod
// 16), combined pairwise in a fixed order: the lanes vectorize on every path, and since the lane
// count is the code's and not the ISA's, every path sums in the same order (the same bits).
constexpr int kReductionLanes = 16;

float combine(float (&lanes)[kReductionLanes], float (*op)(float, float)) {
  for (int width = kReductionLanes / 2; width > 0; width /= 2) {
    for (int l = 0; l < width; ++l) lanes[l] = op(lanes[l], lanes[l + width]);
  }
  return lanes[0];
}

float max_of(const float* x, int64_t n) {
  float lanes[kReductionLanes];
  std::fill(lanes, lanes + kReductionLanes, -std::numeric_limits<float>::infinity());
  int64_t j = 0;
  for (; j + kReductionLanes <= n; j += kReductionLanes) {
    for (int l = 0; l < kReductionLanes; ++l) lanes[l] = x[j + l] > lanes[l] ? x[j + l] : lanes[l];
  }
  for (int l = 0; j < n; ++j, ++l) lanes[l] = x[j] > lanes[l] ? x[j] : lanes[l];
  return combine(lanes, [](float a, float b) { return b > a ? b : a; });
}

float sum_of(const float* x, int64_t n) {
  float lanes[kReductionLanes] = {};
  int64_t j = 0;
  for (; j + kReductionLanes <= n; j += kReductionLanes) {
    for (int l = 0; l < kReductionLanes; ++l) lanes[l] += x[j + l];
  }
  for (int l = 0; j < n; ++j, ++l) lanes[l] += x[j];
  return combine(lanes, [](float a, float b) { return a + b; });
}

// One score row's softmax in place over its first `keys` entries (masked ones -inf -> 0): the
// max-shifted exponentials (one vectorized loop) and their total; returns 1 / total.
float softmax_row(const AttentionMask& mask, int64_t t, int64_t keys, float scale, float* scores) {
  apply_mask(mask, t, keys, scale, scores);
  const float max_score = max_of(scores, keys);
  for (int64_t j = 0; j < keys; ++j) {
    scores[j] = scores[j] == -std::numeric_limits<float>::infinity() ? 0.0f : exp_approx(scores[j] - max_score);
  }
  return 1.0f / sum_of(scores, keys);
}

// kv head kvh's keys transposed into kt[d, j] ([head_dim][padded keys], the padding zero), 16 keys
// at a time: each d's 16 keys fill one cache line of kt while the 16 key rows stay in L1 (key by
// key, every element went to another line of kt, which at head_dim 64 and 256 keys outgrows L1:
// a quarter of the vision tower's attention).
void transpose_keys(const float* k, int64_t kv_len, int64_t kv_heads, int64_t kvh, int64_t head_dim, float* kt) {
  constexpr int64_t kKeys = 16;
  const int64_t padded = attention_padded_keys(kv_len), k_stride = kv_heads * head_dim;
  for (int64_t j0 = 0; j0 < kv_len; j0 += kKeys) {
    const int64_t n = std::min(kKeys, kv_len - j0);
    const float* kj = k + j0 * k_stride + kvh * head_dim;
    for (int64_t d = 0; d < head_dim; ++d) {
      for (int64_t j = 0; j < n; ++j) kt[d * padded + j0 + j] = kj[j * k_stride + d];
    }
  }
  for (int64_t d = 0; d < head_dim; ++d) std::fill(kt + d * padded + kv_len, kt + (d + 1) * padded, 0.0f);
}

// Query heads [h_begin, h_end), in blocks of kQueryRows queries: each kv head's keys transposed
// once when its first query head comes, so scores are broadcast-multiply-adds over contiguous key
// vectors shared by the block's queries; then each row's max-shifted softmax, and the value rows
// accumulated for a few queries at a time. A (head, query) row's bits depend neither on the
// blocks nor on which heads are computed together: every score and output is the same chain.
void attention_heads(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads, int64_t kv_heads,
                     int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch, int64_t h_begin,
                     int64_t h_end) {
  const int64_t group = q_heads / kv_heads, padded = attention_padded_keys(kv_len);
  float* const kt = scratch + kAttentionQueryBlock * padded;
  const MaskBounds bounds = mask_bounds(mask, kv_len);
  int64_t transposed = -1;  // the kv head whose keys kt holds
  for (int64_t h = h_begin; h < h_end; ++h) {
    const int64_t kvh = h / group;
    if (kvh != transposed) transpose_keys(k, kv_len, kv_heads, kvh, head_dim, kt);
    transposed = kvh;
    for (int64_t t0 = 0; t0 < q_len; t0 += kQueryRows) {
      QueryBlock b{};
      b.scores = scratch;
      b.stride = padded;
      b.rows = static_cast<int>(std::min<int64_t>(kQueryRows, q_len - t0));
      float* rows_out[kQueryRows];
      float inv_total[kQueryRows];
      for (int r = 0; r < b.rows; ++r) {
        b.q[r] = q + ((t0 + r) * q_heads + h) * head_dim;
        b.keys[r] = visible_prefix(mask, bounds, t0 + r, kv_len);
        b.block_keys = std::max(b.block_keys, b.keys[r]);
        rows_out[r] = out + ((t0 + r) * q_heads + h) * v_dim;
      }
      for (int64_t j0 = 0; j0 < b.block_keys; j0 += kKeyTile) score_tile_rows(b, kt, head_dim, j0);
      for (int r = 0; r < b.rows; ++r) {
        float* row = b.scores + r * padded;
        inv_total[r] = softmax_row(mask, t0 + r, b.keys[r], scale, row);
        std::fill(row + b.keys[r], row + b.block_keys, 0.0f);  // past the row's prefix: p = 0
      }
      weighted_values(b, v + kvh * v_dim, kv_heads * v_dim, v_dim, inv_total, rows_out);
    }
  }
}

}  // namespace attention_fast
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE
