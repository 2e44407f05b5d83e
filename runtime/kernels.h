// Compute kernels on float32 row-major buffers. Each kernel with a fast path also has a scalar
// reference (double accumulation), always built, used as the oracle in tests and by
// `--kernels reference`. Kernels know nothing of the IR.
#pragma once

#include <cstdint>
#include <vector>

namespace loopvla::kernels {

enum class Mode : uint8_t { kReference, kFast };

// y[rows, out] = x[rows, in] * w[out, in]^T (+ bias[out] when not null).
void linear(Mode mode, const float* x, int64_t rows, int64_t in, const float* w, int64_t out, const float* bias, float* y);

// y = x / sqrt(mean(x^2) + eps) * gamma, per row of `dim` elements.
void rms_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, double eps, float* y);

void add(const float* a, const float* b, float* y, int64_t n);
void mul(const float* a, const float* b, float* y, int64_t n);
void silu(const float* x, float* y, int64_t n);
void gelu(const float* x, float* y, int64_t n);       // x * Phi(x), erf form
void gelu_tanh(const float* x, float* y, int64_t n);  // tanh approximation

// Rows of `table` picked by `ids` (already range-checked by the caller).
void embed(const float* table, int64_t hidden, const int64_t* ids, int64_t count, float* y);

struct RopeParams {
  double theta = 10000.0;
  int64_t head_dim = 0;
  enum class Scaling : uint8_t { kNone, kLinear, kLlama3 } scaling = Scaling::kNone;
  double factor = 1.0;
  double low_freq_factor = 1.0;
  double high_freq_factor = 4.0;
  double original_max_positions = 8192;
  std::vector<int64_t> mrope_section;  // empty: 1-D positions
  bool mrope_interleaved = false;
};

// Inverse frequencies of the rotary pairs, scaling applied: head_dim/2 values.
std::vector<double> rope_inverse_frequencies(const RopeParams& p);

// cos/sin tables [seq, head_dim/2] for positions [seq] (1-D) or [3, seq] (t, h, w rows; M-RoPE
// picks each pair's axis by mrope_section, interleaved or in chunks). Angles in double.
void rope_tables(const RopeParams& p, const int64_t* positions, int64_t seq, float* cos_out, float* sin_out);

// As rope_tables, reading angles of positions below `table_rows` from precomputed 1-D tables
// [table_rows, head_dim/2] (built by rope_tables over 0..table_rows-1, so the values are the same
// bits) and computing the rest.
void rope_tables_lookup(const RopeParams& p, const int64_t* positions, int64_t seq, const float* cos_table, const float* sin_table,
                        int64_t table_rows, float* cos_out, float* sin_out);

// LoopVLA's loop-index encoding PE(n) for iteration n (1-based): out[2i] = sin(n / base^(2i/dim)),
// out[2i+1] = cos(n / base^(2i/dim)).
void loop_index_encoding(int64_t iteration, int64_t dim, double base, float* out);

// Rotate-half RoPE in place on x[seq, heads, head_dim] with tables from rope_tables.
void rope_apply(float* x, int64_t seq, int64_t heads, int64_t head_dim, const float* cos_t, const float* sin_t);

enum class MaskKind : uint8_t { kNone, kCausal, kStructured };

// Token roles for the structured mask (LoopVLA's M).
inline constexpr int64_t kContextToken = 0;      // text and vision
inline constexpr int64_t kActionToken = 1;
inline constexpr int64_t kSufficiencyToken = 2;

struct AttentionMask {
  MaskKind kind = MaskKind::kCausal;
  const int64_t* token_types = nullptr;  // [seq], structured only
  bool action_bidirectional = false;     // structured: action tokens see each other
};

// Whether query i may attend to key j. Structured: causal, except that sufficiency tokens see every
// sufficiency token, no other token sees a sufficiency token, and (bidirectional) action tokens see
// every action token.
inline bool mask_allows(const AttentionMask& m, int64_t i, int64_t j) {
  if (m.kind == MaskKind::kNone) return true;
  if (m.kind == MaskKind::kStructured) {
    const int64_t ti = m.token_types[i], tj = m.token_types[j];
    if (tj == kSufficiencyToken) return ti == kSufficiencyToken;
    if (m.action_bidirectional && ti == kActionToken && tj == kActionToken) return true;
  }
  return j <= i;
}

// out[q_len, q_heads, v_dim] = softmax(q k^T * scale + mask) v per head; query head h reads kv
// head h / (q_heads / kv_heads) (grouped-query attention). Causal and structured masks need
// q_len == kv_len; `none` allows cross-attention between different lengths.
void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out);

// y = (x - mean) / sqrt(var + eps) * gamma + beta, per row of `dim` elements.
void layer_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, const float* beta, double eps, float* y);
void relu(const float* x, float* y, int64_t n);
void sigmoid(const float* x, float* y, int64_t n);

}  // namespace loopvla::kernels
