// Compute kernels on float32 row-major buffers. Each kernel with a fast path also has a scalar
// reference (double accumulation), always built, used as the oracle in tests and by
// `--kernels reference`. Kernels know nothing of the IR. The fast paths never allocate: a kernel
// that needs working memory takes a `scratch` buffer whose size the matching *_scratch_floats
// function gives, so generated runtimes can size it once at open.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "runtime/exec_context.h"

namespace loopvla::kernels {

enum class Mode : uint8_t { kReference, kFast };

// A quantized linear layer kept quantized in memory (pack_quantized_linear). The fast path is a
// true int8 x int8 GEMM (runtime/kernels/gemm_int8.inc): each row of x is quantized dynamically to
// u8 with a zero point (asymmetric: see quantize_activation_row), multiplied with the s8 codes
// (int4 codes unpacked to s8 per column tile) in s32 (AVX512-VNNI VPDPBUSD, or the same integers
// portably), the zero point removed exactly with the codes' column sums, and rescaled in f32.
// `panel_scratch` is the working memory of the single-threaded call (the threaded call takes the
// context's scratch instead).
struct QuantizedPanels {
  const uint8_t* codes = nullptr;
  const float* scales = nullptr;
  int bits = 0;                    // 8 or 4; 0: not quantized
  int64_t group = 0;               // inputs per scale (int8: all of them)
  float* panel_scratch = nullptr;  // quantized_panel_scratch_floats(in) floats; one call at a time
};

// A linear layer's weights w[out, in]: `plain` (row-major, read by the reference), `packed`
// (pack_linear_weights, read by the fast path) or `quantized` (read by the fast path instead of
// `packed`). Any may be absent when its mode is never used.
struct LinearWeights {
  const float* plain = nullptr;
  const float* packed = nullptr;
  QuantizedPanels quantized = {};
  const uint16_t* bf16 = nullptr;  // pack_bf16_linear_weights layout: when set, the bf16 GEMM runs (both modes)
  // BF16 weights in f32 compute, held at half the size: pack_bf16_linear_weights' layout, read by
  // the f32 GEMM in place of `packed` (fast) and of `plain` (reference), widened to f32 as loaded
  // (exact): the same bits as those values in f32.
  const uint16_t* packed_bf16_values = nullptr;
};

// The fast path's layout: panels of kLinearPanel outputs (the last padded with zeros), each
// stored k-major: packed[(panel * in + k) * kLinearPanel + c] = w[panel * kLinearPanel + c, k].
inline constexpr int64_t kLinearPanel = 32;
inline int64_t packed_linear_floats(int64_t out, int64_t in) { return (out + kLinearPanel - 1) / kLinearPanel * kLinearPanel * in; }
void pack_linear_weights(const float* w, int64_t out, int64_t in, float* packed);

// Quantized panels from the quantize pass's payload (int8: u8[out, in]; int4: u8[out, in / 2],
// low nibble = even column) and scales f32[out, in / group]; padded outputs and inputs get code 0,
// padded outputs scale 0. Layout (VNNI order): per panel of kLinearPanel outputs, per quad q of
// inputs 4q..4q+3 (in rounded up to 4), per output c, the 4 codes: int8 byte
// e = ((panel * quads + q) * 32 + c) * 4 + j holds code(panel * 32 + c, 4q + j); int4 keeps code e
// in nibble e % 2 (low first) of byte e / 2, so unpacking is expanding each byte into two signed
// nibbles. Scales [panel][in / group][32]. Either output may be null when only the other is wanted.
inline constexpr int64_t kQuantizedPanelBlock = 2;  // panels per column tile of the int8 GEMM
inline int64_t quantized_quads(int64_t in) { return (in + 3) / 4; }
inline int64_t quantized_panel_code_bytes(int64_t out, int64_t in, int bits) {
  return packed_linear_floats(out, quantized_quads(in) * 4) * bits / 8;
}
inline int64_t quantized_panel_scale_floats(int64_t out, int64_t in, int64_t group) { return packed_linear_floats(out, in) / group; }
inline int64_t quantized_panel_scratch_floats(int64_t in) { return kQuantizedPanelBlock * kLinearPanel * (in + 4); }
void pack_quantized_linear(const uint8_t* payload, const float* scale, int64_t out, int64_t in, int bits, int64_t group, uint8_t* codes,
                           float* scales);

// The int8 GEMM's dynamic activation quantization, per row of x: the range [lo, hi] of the row
// with 0 included, s = (hi - lo) / 255 (1 when the row is all zeros), inv = 1 / s,
// z = nearbyint(-lo * inv) (0..255) and q[k] = clamp(nearbyint(x[k] * inv) + z, 0, 255), all in
// f32 round-to-nearest-even, so x[k] ~ s * (q[k] - z). Asymmetric rather than symmetric: VPDPBUSD
// multiplies unsigned by signed bytes, so a u8 activation with a zero point is the instruction's
// own form (the zero point costs one column sum per weight, exact in integers), and it spends all
// 256 levels on the row's actual range (post-SwiGLU rows are far from symmetric). The s32 sum of a
// segment, sum (q - z) * code, is exact for segments up to 65536 inputs.
// Per output: acc = 0; for each segment (int4: a scale group; int8: kInt8SegmentInputs inputs)
// acc = fma(float(s32 segment sum), weight scale, acc); y = fma(acc, s, bias or 0).
inline constexpr int64_t kInt8SegmentInputs = 2048;
void quantize_activation_row(const float* x, int64_t in, uint8_t* q, float* scale, int32_t* zero);

// y[rows, out] = x[rows, in] * w[out, in]^T (+ bias[out] when not null). Fast: each element is
// the sequential dot product over k (fused multiply-add where the ISA has it) plus bias, so a row
// gives the same bits whichever other rows it is computed with.
void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y);

// --- Threaded kernels (runtime/exec_context.h): the same bits as the single-threaded calls above
// and below, for any thread count; scratch from the context, sized by the *_context_scratch_floats.

// Rows the f32 and bf16 GEMMs repack x in (a multiple of every ISA's register tile height).
inline constexpr int64_t kGemmRowTile = 6;
inline int64_t round_up_rows(int64_t rows) { return (rows + kGemmRowTile - 1) / kGemmRowTile * kGemmRowTile; }
// linear with a context: x repacked once (all threads), output columns split between threads;
// quantized weights dequantized per column tile into each thread's panel block.
// (The int8 GEMM keeps each row's u8 codes, scale and zero point in the first part.)
inline int64_t linear_context_scratch_floats(int64_t rows, int64_t in, int threads) {
  return round_up_rows(rows) * (in + 4) + threads * quantized_panel_scratch_floats(in);
}
void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y,
            const ExecContext& context);

// --- bf16 compute: weights rounded to bf16 once (packed), x rounded to bf16 (nearest-even,
// denormals to zero: VCVTNEPS2BF16) at the GEMM input, products accumulated in f32. Each output is
// the chain over k pairs p of acc = fma(x[2p+1], w[2p+1], acc) then fma(x[2p], w[2p], acc) from 0
// (denormal inputs and results flushed: exactly VDPBF16PS), then + bias. The AVX512-BF16 path and
// the portable one (Mode::kReference, and kFast where the ISA lacks it) give the same bits.
// Layout: panels of kLinearPanel outputs, k pairs in order, per pair 32 outputs x {k even, k odd}:
// packed[((panel * pairs + p) * 32 + c) * 2 + j] = bf16(w[panel * 32 + c, 2p + j]), zero-padded.
inline int64_t bf16_pairs(int64_t in) { return (in + 1) / 2; }
inline int64_t packed_bf16_linear_elements(int64_t out, int64_t in) { return (out + kLinearPanel - 1) / kLinearPanel * kLinearPanel * bf16_pairs(in) * 2; }
void pack_bf16_linear_weights(const float* w, int64_t out, int64_t in, uint16_t* packed);       // rounds to bf16
void pack_bf16_linear_weights(const uint16_t* w, int64_t out, int64_t in, uint16_t* packed);    // bf16 bits as they are
// Whether the bf16 GEMM runs on AVX512-BF16 instructions on the active ISA path (else the portable path).
bool bf16_gemm_uses_avx512();

// --- ISA paths. One binary carries every path (runtime/kernels/isa_*.cpp, each compiled for its
// ISA); the best one the CPU has (CPUID, asked once) is chosen on first use, or the one named by
// the environment variable LOOPVLA_ISA (portable|avx2|avx512|avx512bf16). The paths:
//   portable    x86-64 baseline (SSE2): f32 GEMM and attention without fused multiply-adds,
//               the bf16 and int8 GEMMs on portable integer / fma code
//   avx2        AVX2 + FMA: 8-lane f32 GEMM and attention
//   avx512      AVX-512 F/BW/DQ/VL: 16-lane f32 GEMM and attention
//   avx512bf16  avx512 + AVX512-BF16 + AVX512-VNNI: bf16 GEMM on VDPBF16PS, int8 on VPDPBUSD
// Bits: avx2, avx512 and avx512bf16 compute the f32 kernels with the same fused multiply-add
// chains (identical bits); portable has no FMA (within tolerance, not identical). The bf16 and
// int8 GEMMs give the same bits on every path. (No AMX path: this machine has no AMX to test one.)
enum class Isa : uint8_t { kPortable, kAvx2, kAvx512, kAvx512Bf16 };
inline constexpr Isa kAllIsas[] = {Isa::kPortable, Isa::kAvx2, Isa::kAvx512, Isa::kAvx512Bf16};
const char* isa_name(Isa isa);
// The path named `name`; InputError naming the value and the accepted ones when there is none.
Isa parse_isa(const std::string& name);
bool isa_supported(Isa isa);  // by this CPU (and this build: non-x86 builds have portable only)
Isa best_isa();               // the best supported path
// The path kernels run on: set_isa's, else LOOPVLA_ISA's (read once; InputError when unknown or
// not supported by this CPU), else best_isa().
Isa active_isa();
// Forces a path for the whole process (tests, benchmarks); InputError when the CPU lacks it.
void set_isa(Isa isa);

// y = x / sqrt(mean(x^2) + eps) * gamma, per row of `dim` elements.
void rms_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, double eps, float* y);

void add(const float* a, const float* b, float* y, int64_t n);
// sum = a + b and y = rms_norm(sum) * gamma, row by row (the same arithmetic as add then rms_norm).
void add_rms_norm(const float* a, const float* b, int64_t rows, int64_t dim, const float* gamma, double eps, float* sum, float* y);
void mul(const float* a, const float* b, float* y, int64_t n);
// x / (1 + e^-x) with the active ISA path's exponential (within a few float ulps; the FMA paths
// agree bit for bit): libm's expf is a call per element, which kept the MLP's activation scalar.
void silu(const float* x, float* y, int64_t n);
// x Phi(x), the erf form, as 0.5 x erfc(-x / sqrt 2) with the active path's exponential (within
// a few float ulps, plus up to x^2 for negative x: e^(-x^2/2) carries x^2's rounding; below x of
// about -13, where the exponential's argument is clamped at -87, within 2e-38 absolute).
void gelu(const float* x, float* y, int64_t n);
// The tanh approximation, computed as x / (1 + e^-2u) (u the tanh's argument) with the same
// exponential as silu (within a few float ulps; the vision tower's MLP activation).
void gelu_tanh(const float* x, float* y, int64_t n);

// Rows of `table` picked by `ids` (already range-checked by the caller).
void embed(const float* table, int64_t hidden, const int64_t* ids, int64_t count, float* y);
// The same from a BF16 table held as its raw bits: each row widened exactly (bits << 16), so y
// equals embed's from the table's f32 copy. Lets a runtime keep a vocabulary-sized table at half
// the bytes when only its gathered rows are ever read as floats.
void embed_bf16(const uint16_t* table, int64_t hidden, const int64_t* ids, int64_t count, float* y);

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

// Rotary pairs a head may have (head_dim <= 1024): the kernels keep per-pair values on the stack.
inline constexpr int64_t kMaxRopePairs = 512;

// Inverse frequencies of the rotary pairs, scaling applied: head_dim/2 values into `inv`.
void rope_inverse_frequencies(const RopeParams& p, double* inv);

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

// The rope op: y = x rotated by the angles of `positions` ([seq] or [3, seq]). With tables
// (cos_table/sin_table [table_rows, head_dim/2], from fold_constants) angles are looked up, else
// computed. `scratch`: rope_scratch_floats(seq, head_dim).
inline int64_t rope_scratch_floats(int64_t seq, int64_t head_dim) { return seq * head_dim; }
void rope(const RopeParams& p, const float* x, const int64_t* positions, int64_t seq, int64_t heads, const float* cos_table,
          const float* sin_table, int64_t table_rows, float* scratch, float* y);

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
// q_len == kv_len; `none` allows cross-attention between different lengths. `scratch`:
// attention_scratch_floats(kv_len, head_dim): one block of queries' scores and one head's keys
// transposed, both padded to a whole number of key blocks.
inline constexpr int64_t kAttentionQueryBlock = 8;  // queries whose scores are computed together (at most)
inline constexpr int64_t kAttentionKeyBlock = 32;   // keys per score tile (at most; the padding unit)
inline int64_t attention_padded_keys(int64_t kv_len) { return (kv_len + kAttentionKeyBlock - 1) / kAttentionKeyBlock * kAttentionKeyBlock; }
inline int64_t attention_scratch_floats(int64_t kv_len, int64_t head_dim) { return attention_padded_keys(kv_len) * (kAttentionQueryBlock + head_dim); }
void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch);
// With a context: query heads split between threads (each with its own scores and keys scratch).
inline int64_t attention_context_scratch_floats(int64_t kv_len, int64_t head_dim, int threads) {
  return threads * attention_scratch_floats(kv_len, head_dim);
}
void attention(Mode mode, const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads,
               int64_t kv_heads, int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out,
               const ExecContext& context);

// y[rows, f] = silu(gate) * up where [gate | up] = x w^T (+ bias), w [2f, in]: the fused MLP
// projection, computed in blocks of rows through `scratch` (gate_up_swiglu_scratch_floats(f)).
inline constexpr int64_t kSwigluRowBlock = 16;
inline int64_t gate_up_swiglu_scratch_floats(int64_t f) { return kSwigluRowBlock * 2 * f; }
void gate_up_swiglu(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t f, const float* bias, float* scratch,
                    float* y);
// With a context: blocks of up to kSwigluContextRows rows (the threaded GEMM streams the weights
// once per block), silu(gate) * up split over rows.
inline constexpr int64_t kSwigluContextRows = 256;
inline int64_t gate_up_swiglu_context_scratch_floats(int64_t rows, int64_t in, int64_t f, int threads) {
  const int64_t block = rows < kSwigluContextRows ? rows : kSwigluContextRows;
  return block * 2 * f + linear_context_scratch_floats(block, in, threads);
}
void gate_up_swiglu(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t f, const float* bias, float* y,
                    const ExecContext& context);

// The fast paths, mode implied: what a generated runtime calls (it never runs the reference), so
// its forward pass does not repeat the mode on every call.
inline void linear(const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y) {
  linear(Mode::kFast, x, rows, in, w, out, bias, y);
}
inline void attention(const float* q, const float* k, const float* v, int64_t q_len, int64_t kv_len, int64_t q_heads, int64_t kv_heads,
                      int64_t head_dim, int64_t v_dim, float scale, const AttentionMask& mask, float* out, float* scratch) {
  attention(Mode::kFast, q, k, v, q_len, kv_len, q_heads, kv_heads, head_dim, v_dim, scale, mask, out, scratch);
}
inline void gate_up_swiglu(const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t f, const float* bias, float* scratch, float* y) {
  gate_up_swiglu(Mode::kFast, x, rows, in, w, f, bias, scratch, y);
}

// y = (x - mean) / sqrt(var + eps) * gamma + beta, per row of `dim` elements.
void layer_norm(const float* x, int64_t rows, int64_t dim, const float* gamma, const float* beta, double eps, float* y);
void relu(const float* x, float* y, int64_t n);
void sigmoid(const float* x, float* y, int64_t n);

// --- Row and index kernels (kernels_rows.cpp): the data movement of the IR's placement ops.

// y[a_count] = a + b, b[b_count] repeated over a (b_count divides a_count).
void add_repeated(const float* a, int64_t a_count, const float* b, int64_t b_count, float* y);
// y[dim] = mean over rows of x[rows, dim], accumulated in double.
void mean_rows(const float* x, int64_t rows, int64_t dim, float* y);
// y[count, width] = src rows picked by `rows`.
void gather_rows(const float* src, int64_t width, const int64_t* rows, int64_t count, float* y);
// y = base[seq, width] with rows `rows[i]` replaced by values[i]. Returns false (y partly
// written) when a row is outside 0..seq-1.
bool scatter_rows(const float* base, int64_t seq, int64_t width, const float* values, const int64_t* rows, int64_t count, float* y);
// y[rows, count] = columns start..start+count-1 of src[rows, width].
void slice_cols(const float* src, int64_t rows, int64_t width, int64_t start, int64_t count, float* y);
// The positions i with ids[i] in wanted, in order; writes at most `capacity` and returns how
// many there are.
int64_t token_positions(const int64_t* ids, int64_t seq, const int64_t* wanted, int64_t wanted_count, int64_t* out, int64_t capacity);
// The last `count` positions i with ids[i] in wanted, in order (StarVLA gathers the last chunk-many
// action tokens); returns how many there are in all, and writes only when that is at least `count`.
int64_t last_token_positions(const int64_t* ids, int64_t seq, const int64_t* wanted, int64_t wanted_count, int64_t* out, int64_t count);
// Token roles for the structured mask (kContextToken, kActionToken, kSufficiencyToken).
void token_types(const int64_t* ids, int64_t seq, const int64_t* action_ids, int64_t action_count, const int64_t* sufficiency_ids,
                 int64_t sufficiency_count, int64_t* out);
// Whether every id lies in 0..vocab-1; else the index of the first that does not in *bad.
bool ids_in_range(const int64_t* ids, int64_t count, int64_t vocab, int64_t* bad);

// --- Weight decoding (passes/quantize.cpp documents the encodings).

// w[rows, cols] = int8 payload * scale[row].
void dequantize_int8(const uint8_t* payload, const float* scale, int64_t rows, int64_t cols, float* w);
// w[rows, cols] = signed nibble (low nibble first) * scale[row, col / group].
void dequantize_int4(const uint8_t* payload, const float* scale, int64_t rows, int64_t cols, int64_t group, float* w);

}  // namespace loopvla::kernels
