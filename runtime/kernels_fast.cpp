// Fast kernels: a register-tiled GEMM and an attention over transposed keys, written with GCC/Clang vector
// extensions so the compiler maps them onto the ISA this file is built for (AVX-512, AVX2/FMA or
// SSE). They never allocate: generated runtimes call them inside a step that must not touch the
// heap, and the interpreter calls the very same functions, which is what makes the two
// bit-identical.
//
// `linear` reads weights packed once (pack_linear_weights: panels of kLinearPanel outputs, k-major)
// so its inner loop is a broadcast-multiply-add over contiguous weight rows.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "runtime/kernels_impl.h"

namespace loopvla::kernels {
namespace fast {
namespace {

#if defined(__AVX512F__)
constexpr int kLanes = 16;
#else
constexpr int kLanes = 8;
#endif
using Vec = float __attribute__((vector_size(kLanes * sizeof(float))));

inline Vec load(const float* p) {
  Vec v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

// Register tile: R rows x P panels, as many accumulators as the ISA has registers for.
#if defined(__AVX512F__)
constexpr int kTileRows = 6, kTilePanels = 2;  // 24 of 32 zmm accumulate
#else
constexpr int kTileRows = 3, kTilePanels = 1;  // 12 of 16 ymm accumulate
#endif

// y[R rows, P panels' outputs] for rows x[0..R): acc = fma chain over k of x[r, k] times the
// packed panel row k. Each output element is the plain sequential dot product (with FMA where the
// ISA has it), whatever tile computed it.
template <int R, int P>
void tile(const float* x, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t y_stride) {
  constexpr int kVecs = kLinearPanel / kLanes;
  Vec acc[R][P * kVecs] = {};
  for (int64_t k = 0; k < in; ++k) {
    Vec wv[P * kVecs];
    for (int p = 0; p < P; ++p) {
      for (int v = 0; v < kVecs; ++v) wv[p * kVecs + v] = load(panels + (p * in + k) * kLinearPanel + v * kLanes);
    }
    for (int r = 0; r < R; ++r) {
      const float xr = x[r * in + k];
      for (int v = 0; v < P * kVecs; ++v) acc[r][v] += xr * wv[v];
    }
  }
  const int64_t width = std::min<int64_t>(P * kLinearPanel, out_left);
  for (int r = 0; r < R; ++r) {
    float sums[P * kLinearPanel];
    std::memcpy(sums, acc[r], sizeof sums);
    for (int64_t c = 0; c < width; ++c) y[r * y_stride + c] = bias != nullptr ? sums[c] + bias[c] : sums[c];
  }
}

// The last rows (fewer than kTileRows) of a panel block.
template <int P, int R = kTileRows - 1>
void tail_rows(int rows, const float* x, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t y_stride) {
  if constexpr (R > 0) {
    if (rows == R) return tile<R, P>(x, in, panels, out_left, bias, y, y_stride);
    tail_rows<P, R - 1>(rows, x, in, panels, out_left, bias, y, y_stride);
  }
}

template <int P>
void panel_block(const float* x, int64_t rows, int64_t in, const float* panels, int64_t out_left, const float* bias, float* y, int64_t out) {
  int64_t r = 0;
  for (; r + kTileRows <= rows; r += kTileRows) tile<kTileRows, P>(x + r * in, in, panels, out_left, bias, y + r * out, out);
  if (r < rows) tail_rows<P>(static_cast<int>(rows - r), x + r * in, in, panels, out_left, bias, y + r * out, out);
}

// Panels [first, first + count) of `q` dequantized into the packed f32 layout at `dst`: each value
// is float(code) * scale, the product dequantize_int8/int4 compute, so the GEMM sees the same bits.
void dequantize_panels(const QuantizedPanels& q, int64_t in, int64_t first, int count, float* dst) {
  const int64_t groups = in / q.group;
  for (int p = 0; p < count; ++p) {
    const int64_t panel = first + p;
    float* out = dst + p * in * kLinearPanel;
    for (int64_t g = 0; g < groups; ++g) {
      const float* s = q.scales + (panel * groups + g) * kLinearPanel;
      for (int64_t k = g * q.group; k < (g + 1) * q.group; ++k) {
        float* row = out + k * kLinearPanel;
        if (q.bits == 8) {
          const auto* codes = reinterpret_cast<const int8_t*>(q.codes) + (panel * in + k) * kLinearPanel;
          for (int c = 0; c < kLinearPanel; ++c) row[c] = static_cast<float>(codes[c]) * s[c];
        } else {
          const uint8_t* codes = q.codes + (panel * in + k) * kLinearPanel / 2;
          for (int j = 0; j < kLinearPanel / 2; ++j) {
            const auto low = static_cast<int8_t>(static_cast<int8_t>(codes[j] << 4) >> 4);  // sign-extended nibbles
            const auto high = static_cast<int8_t>(static_cast<int8_t>(codes[j]) >> 4);
            row[2 * j] = static_cast<float>(low) * s[2 * j];
            row[2 * j + 1] = static_cast<float>(high) * s[2 * j + 1];
          }
        }
      }
    }
  }
}

// scores[j] = sum over d of q[d] kt[d, j] (kt: keys transposed, [head_dim, kv_len]), blocks of
// 4 vectors of keys accumulated in registers.
void key_scores(const float* q, const float* kt, int64_t kv_len, int64_t head_dim, float* scores) {
  int64_t j = 0;
  for (; j + 4 * kLanes <= kv_len; j += 4 * kLanes) {
    Vec acc[4] = {};
    for (int64_t d = 0; d < head_dim; ++d) {
      const float qd = q[d];
      for (int b = 0; b < 4; ++b) acc[b] += qd * load(kt + d * kv_len + j + b * kLanes);
    }
    std::memcpy(scores + j, acc, sizeof acc);
  }
  for (; j < kv_len; ++j) {
    float sum = 0;
    for (int64_t d = 0; d < head_dim; ++d) sum += q[d] * kt[d * kv_len + j];
    scores[j] = sum;
  }
}

// e^x for x <= 0 (softmax after the max shift), branch-free so loops over it vectorize: x = n ln2 + r
// with |r| <= ln2 / 2, e^r by a degree-6 polynomial (Taylor, within 2 float ulps on that range),
// times 2^n built in the exponent bits. Below -87 the result is 2^-126 (e^x is below float's
// normal range there); NaN stays NaN (an overflowed score must not turn into a weight).
inline float exp_approx(float input) {
  const float x = input > -87.0f ? input : -87.0f;  // NaN takes the clamp, then is restored below
  const float n = std::nearbyint(x * 1.44269504088896341f);
  const float r = x - n * 0.693145751953125f - n * 1.428606765330187e-06f;  // ln2 in two parts
  float p = 1.0f / 720.0f;
  p = p * r + 1.0f / 120.0f;
  p = p * r + 1.0f / 24.0f;
  p = p * r + 1.0f / 6.0f;
  p = p * r + 0.5f;
  p = p * r + 1.0f;
  p = p * r + 1.0f;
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
    for (int64_t d = 0; d < v_dim; ++d) out[d] += p[j] * v[j * v_stride + d];
  }
  for (int64_t d = 0; d < v_dim; ++d) out[d] *= inv_total;
}

}  // namespace

void linear_packed(const float* x, int64_t rows, int64_t in, const float* packed, int64_t out, const float* bias, float* y) {
  // A block of panels (in x 64 floats: 512 KB at in = 2048) stays in L2 while every block of rows
  // passes over it.
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  int64_t p = 0;
  for (; p + kTilePanels <= panels; p += kTilePanels) {
    const int64_t first = p * kLinearPanel;
    panel_block<kTilePanels>(x, rows, in, packed + first * in, out - first, bias ? bias + first : nullptr, y + first, out);
  }
  for (; p < panels; ++p) {
    const int64_t first = p * kLinearPanel;
    panel_block<1>(x, rows, in, packed + first * in, out - first, bias ? bias + first : nullptr, y + first, out);
  }
}

// As linear_packed, each block of panels first dequantized into the caller's panel scratch (one
// block: in x 64 floats, L2-sized at these widths); the tile then runs on it unchanged.
void linear_quantized(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y) {
  static_assert(kTilePanels <= kQuantizedPanelBlock, "the panel scratch holds one block of panels");
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  int64_t p = 0;
  for (; p + kTilePanels <= panels; p += kTilePanels) {
    const int64_t first = p * kLinearPanel;
    dequantize_panels(q, in, p, kTilePanels, q.panel_scratch);
    panel_block<kTilePanels>(x, rows, in, q.panel_scratch, out - first, bias ? bias + first : nullptr, y + first, out);
  }
  for (; p < panels; ++p) {
    const int64_t first = p * kLinearPanel;
    dequantize_panels(q, in, p, 1, q.panel_scratch);
    panel_block<1>(x, rows, in, q.panel_scratch, out - first, bias ? bias + first : nullptr, y + first, out);
  }
}

// Per kv head: its keys transposed once (kt[d, j]), so a query's scores are broadcast-multiply-adds
// over contiguous key vectors (score_j = sequential sum over d of q_d k_jd); then a max-shifted
// softmax and the value rows accumulated.
void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch) {
  const int64_t group = q_heads / kv_heads;
  float* const scores = scratch;
  float* const kt = scratch + kv_len;
  for (int64_t kvh = 0; kvh < kv_heads; ++kvh) {
    for (int64_t j = 0; j < kv_len; ++j) {
      const float* kj = k + (j * kv_heads + kvh) * head_dim;
      for (int64_t d = 0; d < head_dim; ++d) kt[d * kv_len + j] = kj[d];
    }
    for (int64_t h = kvh * group; h < (kvh + 1) * group; ++h) {
      for (int64_t t = 0; t < q_len; ++t) {
        const float* qt = q + (t * q_heads + h) * head_dim;
        key_scores(qt, kt, kv_len, head_dim, scores);
        apply_mask(mask, t, kv_len, scale, scores);
        float max_score = -std::numeric_limits<float>::infinity();
        for (int64_t j = 0; j < kv_len; ++j) max_score = std::max(max_score, scores[j]);
        float total = 0;
        for (int64_t j = 0; j < kv_len; ++j) {
          scores[j] = scores[j] == -std::numeric_limits<float>::infinity() ? 0.0f : exp_approx(scores[j] - max_score);
          total += scores[j];
        }
        weighted_values(scores, v + kvh * v_dim, kv_heads * v_dim, kv_len, v_dim, 1.0f / total, out + (t * q_heads + h) * v_dim);
      }
    }
  }
}

}  // namespace fast

void pack_linear_weights(const float* w, int64_t out, int64_t in, float* packed) {
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    float* panel = packed + first * in;
    for (int64_t k = 0; k < in; ++k) {
      for (int64_t c = 0; c < kLinearPanel; ++c) panel[k * kLinearPanel + c] = first + c < out ? w[(first + c) * in + k] : 0.0f;
    }
  }
}

void pack_quantized_linear(const uint8_t* payload, const float* scale, int64_t out, int64_t in, int bits, int64_t group, uint8_t* codes,
                           float* scales) {
  const int64_t groups = in / group;
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    for (int64_t c = 0; c < kLinearPanel; ++c) {
      const int64_t o = first + c;
      if (scales != nullptr) {
        for (int64_t g = 0; g < groups; ++g) scales[(first / kLinearPanel * groups + g) * kLinearPanel + c] = o < out ? scale[o * groups + g] : 0.0f;
      }
      if (codes == nullptr) continue;
      for (int64_t k = 0; k < in; ++k) {
        const int64_t at = (first * in + k * kLinearPanel + c);  // the code's index in panel order
        if (bits == 8) {
          codes[at] = o < out ? payload[o * in + k] : 0;
          continue;
        }
        const uint8_t byte = o < out ? payload[(o * in + k) / 2] : 0;
        const auto nibble = static_cast<uint8_t>(k % 2 == 0 ? byte & 0xf : byte >> 4);
        uint8_t& dst = codes[at / 2];
        dst = c % 2 == 0 ? static_cast<uint8_t>((dst & 0xf0) | nibble) : static_cast<uint8_t>((dst & 0x0f) | (nibble << 4));
      }
    }
  }
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y) {
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast::linear_quantized(x, rows, in, w.quantized, out, bias, y);
  fast::linear_packed(x, rows, in, w.packed, out, bias, y);
}

void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch) {
  if (mode == Mode::kReference) {
    return reference::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out);
  }
  fast::attention(q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out, scratch);
}

}  // namespace loopvla::kernels
