// The int8 x int8 GEMM (scheme in runtime/kernels.h, quantize_activation_row): each row of x is
// quantized to u8 codes with a scale and zero point (16 lanes at a time on AVX-512), the weight
// codes (pack_quantized_linear's VNNI order; int4 unpacked to s8 per column tile) are multiplied
// in s32 per segment, the zero point is removed with the codes' column sums (exact integers,
// computed per column tile: on VNNI one VPDPBUSD with u8 ones per 64 codes, 1/M of the GEMM's
// work), and the segment sums are rescaled in f32 with fused multiply-adds. The loop nest is
// gemm_driver.h's: column tiles of 2 panels (each thread a contiguous range) -> k blocks of one
// int8 segment (2048 inputs: the tile's 128 KB of codes stay in L2) -> row tiles of 6 rows.
//
// Two register tiles with the same arithmetic: VPDPBUSD (AVX512-VNNI: 6 rows x 64 outputs, 24 zmm
// of s32 that stay in registers for a whole segment; the f32 partial sums wait in L1) and a
// portable one (plain integer loops the compiler vectorizes). Integer sums are exact and the float
// steps are the same correctly rounded operations in the same order, so every path gives the same
// bits, whatever the thread count and whichever rows are computed together.
// Included by isa_table.inc inside one ISA path's namespace; never allocates.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "runtime/kernels/gemm_driver.h"
#include "runtime/kernels/internal.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif
#if defined(__AVX512VNNI__) && defined(__AVX512BW__) && defined(__AVX512F__)
#define LOOPVLA_AVX512_VNNI 1
#endif

namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE {
namespace {
namespace int8_gemm {

constexpr int kTileRows = 6;
constexpr int kTilePanels = static_cast<int>(kQuantizedPanelBlock);
constexpr int64_t kTileOutputs = kTilePanels * kLinearPanel;
constexpr int64_t kQuadBytes = kLinearPanel * 4;              // one panel's codes for one quad of inputs
constexpr int64_t kBlockQuads = kInt8SegmentInputs / 4;       // the k block: one int8 segment
constexpr int64_t kRowMetaBytes = sizeof(float) + sizeof(int32_t);  // a quantized row's scale and zero point
static_assert(kGemmRowTile % kTileRows == 0, "the quantized x is padded to kGemmRowTile rows");

// Scratch is float storage used as bytes: values go in and out by memcpy.
template <class T>
T load_at(const std::byte* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class T>
void store_at(std::byte* p, T v) {
  std::memcpy(p, &v, sizeof v);
}

// quantize_activation_row's scheme (kernels.h), written so every ISA gives the same bits: the
// scalar steps below, and on AVX-512 the same steps 16 lanes at a time. The range is exact either
// way (the minimum of the same values, NaN skipped: every comparison with it is false; a lane
// starts at +0 like the scalar loop, and -0 never replaces it), and each code is the same
// correctly rounded multiply, round-to-nearest-even and add, clamped alike (VMAXPS(t, 0) gives 0
// for NaN as `t >= 0 ? t : 0` does; -0 and +0 both become code 0).
struct RowScale {
  float s, inv, zf;
};
RowScale row_scale(float lo, float hi) {
  const float range = hi - lo;
  const float s = range > 0.0f ? range / 255.0f : 1.0f;
  const float inv = 1.0f / s;
  const float zf = std::nearbyint(-lo * inv);
  return {s, inv, zf > 255.0f ? 255.0f : zf};  // (cannot exceed 255 but for rounding at the edge)
}

#if defined(__AVX512F__) && defined(__AVX512BW__)
// (The maskz forms with all lanes throughout: GCC 12 warns falsely about the plain intrinsics'
// undefined sources.)
constexpr __mmask16 kAllLanes = 0xffff;
__mmask16 tail_mask(int64_t n) { return n >= 16 ? kAllLanes : static_cast<__mmask16>((1u << n) - 1); }

void row_range(const float* x, int64_t in, float* lo_out, float* hi_out) {
  __m512 lo = _mm512_setzero_ps(), hi = _mm512_setzero_ps();
  for (int64_t k = 0; k < in; k += 16) {
    // (the tail's absent lanes load 0, which changes neither: lo <= 0 <= hi throughout)
    const __m512 v = _mm512_maskz_loadu_ps(tail_mask(in - k), x + k);
    lo = _mm512_maskz_min_ps(kAllLanes, v, lo);  // v < lo ? v : lo
    hi = _mm512_maskz_max_ps(kAllLanes, v, hi);  // v > hi ? v : hi
  }
  alignas(64) float lanes_lo[16], lanes_hi[16];
  _mm512_store_ps(lanes_lo, lo);
  _mm512_store_ps(lanes_hi, hi);
  float l = 0.0f, h = 0.0f;
  for (int i = 0; i < 16; ++i) {
    l = lanes_lo[i] < l ? lanes_lo[i] : l;
    h = lanes_hi[i] > h ? lanes_hi[i] : h;
  }
  *lo_out = l;
  *hi_out = h;
}

void row_codes(const float* x, int64_t in, const RowScale& rs, uint8_t* q) {
  const __m512 inv = _mm512_set1_ps(rs.inv), zf = _mm512_set1_ps(rs.zf), top = _mm512_set1_ps(255.0f);
  for (int64_t k = 0; k < in; k += 16) {
    const __mmask16 m = tail_mask(in - k);
    const __m512 v = _mm512_maskz_loadu_ps(m, x + k);
    const __m512 rounded = _mm512_maskz_roundscale_ps(kAllLanes, _mm512_mul_ps(v, inv), _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    const __m512 t = _mm512_maskz_min_ps(kAllLanes, _mm512_maskz_max_ps(kAllLanes, _mm512_add_ps(rounded, zf), _mm512_setzero_ps()), top);
    _mm512_mask_cvtepi32_storeu_epi8(q + k, m, _mm512_maskz_cvttps_epi32(kAllLanes, t));
  }
}
#else
void row_range(const float* x, int64_t in, float* lo_out, float* hi_out) {
  float lo = 0.0f, hi = 0.0f;
  for (int64_t k = 0; k < in; ++k) {
    lo = x[k] < lo ? x[k] : lo;
    hi = x[k] > hi ? x[k] : hi;
  }
  *lo_out = lo;
  *hi_out = hi;
}

void row_codes(const float* x, int64_t in, const RowScale& rs, uint8_t* q) {
  for (int64_t k = 0; k < in; ++k) {
    float t = std::nearbyint(x[k] * rs.inv) + rs.zf;
    t = t >= 0.0f ? t : 0.0f;  // NaN to 0 too
    t = t <= 255.0f ? t : 255.0f;
    q[k] = static_cast<uint8_t>(t);
  }
}
#endif

void quantize_row(const float* x, int64_t in, uint8_t* q, float* scale, int32_t* zero) {
  float lo = 0.0f, hi = 0.0f;
  row_range(x, in, &lo, &hi);
  const RowScale rs = row_scale(lo, hi);
  row_codes(x, in, rs, q);
  for (int64_t k = in; k < quantized_quads(in) * 4; ++k) q[k] = 0;
  *scale = rs.s;
  *zero = static_cast<int32_t>(rs.zf);
}

// x quantized: `rows` rows (a multiple of kTileRows; rows past `valid` all zero codes) of
// `stride` bytes, then each row's scale and zero point.
struct QuantizedX {
  std::byte* codes = nullptr;
  int64_t stride = 0;
  int64_t rows = 0;
  std::byte* meta() const { return codes + rows * stride; }
  static int64_t bytes(int64_t rows, int64_t in) { return rows * (quantized_quads(in) * 4 + kRowMetaBytes); }
};

// Rows [begin, end) of x (end <= the padded rows) into qx.
void quantize_rows(const float* x, int64_t valid, int64_t in, int64_t begin, int64_t end, const QuantizedX& qx) {
  for (int64_t r = begin; r < end; ++r) {
    auto* codes = reinterpret_cast<uint8_t*>(qx.codes + r * qx.stride);
    float s = 1.0f;
    int32_t z = 0;
    if (r < valid) {
      quantize_row(x + r * in, in, codes, &s, &z);
    } else {
      std::memset(codes, 0, static_cast<size_t>(qx.stride));
    }
    store_at(qx.meta() + r * kRowMetaBytes, s);
    store_at(qx.meta() + r * kRowMetaBytes + sizeof(float), z);
  }
}

// What a call multiplies by (one row block of x at a time for the single-threaded call).
struct Problem {
  const QuantizedPanels& q;
  int64_t in, quads, out;
  int64_t segment_quads;  // int8: kBlockQuads; int4: one scale group
  int64_t segments() const { return (quads + segment_quads - 1) / segment_quads; }
  int64_t groups() const { return in / q.group; }
  // Whether a segment's s32 sums and zero-point terms are below 2^24 (|x code| <= 255, |weight
  // code| <= 128 or 8), so that float(sum) - z * float(column sum) in f32 is exact: the same
  // value as float(sum - z * column sum), one fused step instead of an integer multiply.
  bool float_exact() const { return segment_quads * 4 * 255 * (q.bits == 8 ? 128 : 8) < (int64_t{1} << 24); }
  // Working bytes of one column tile: int4 codes unpacked to s8, then the column sums.
  int64_t unpacked_bytes() const { return q.bits == 4 ? kTilePanels * quads * kQuadBytes : 0; }
  int64_t tile_scratch_bytes() const { return unpacked_bytes() + segments() * kTileOutputs * static_cast<int64_t>(sizeof(int32_t)); }
};

Problem problem(const QuantizedPanels& q, int64_t in, int64_t out) {
  return {q, in, quantized_quads(in), out, q.bits == 8 ? kBlockQuads : q.group / 4};
}

// One register tile's operands: the tile's s8 codes (panel_stride bytes apart), its column sums
// [segment][64] and scales (panel stride groups * 32), rows [row0, row0 + 6) of qx, y and bias at
// the tile's first column.
struct Tile {
  const Problem& p;
  const int8_t* w;
  int64_t panel_stride;
  const std::byte* column_sums;
  const float* scales;
  int panels;
  int64_t width;
  const QuantizedX& qx;
  float* y;
  int64_t ldy;
  const float* bias;
  int32_t column_sum(int64_t segment, int64_t c) const { return load_at<int32_t>(column_sums + (segment * kTileOutputs + c) * 4); }
  const float* segment_scales(int64_t segment, int panel) const {
    const int64_t group = p.q.bits == 8 ? 0 : segment;
    return scales + (panel * p.groups() + group) * kLinearPanel;
  }
  float row_scale(int64_t row) const { return load_at<float>(qx.meta() + row * kRowMetaBytes); }
  int32_t row_zero(int64_t row) const { return load_at<int32_t>(qx.meta() + row * kRowMetaBytes + sizeof(float)); }
};

// The portable register tile: per row, per segment the s32 sums of 4-input quads (contiguous
// codes, vectorizable), then acc = fma(float(sum - z * column sum), scale, acc).
[[maybe_unused]] void portable_tile(const Tile& t, int64_t q0, int64_t nq, bool first, bool last, int64_t row0, int rows) {
  const int64_t outputs = t.panels * kLinearPanel;
  for (int r = 0; r < rows; ++r) {
    const int64_t row = row0 + r;
    const auto* xr = reinterpret_cast<const uint8_t*>(t.qx.codes + row * t.qx.stride);
    const int32_t z = t.row_zero(row);
    float part[kTileOutputs] = {};
    if (!first) std::memcpy(part, t.y + r * t.ldy, static_cast<size_t>(t.width) * sizeof(float));
    for (int64_t s0 = q0; s0 < q0 + nq; s0 += t.p.segment_quads) {
      const int64_t s1 = std::min(s0 + t.p.segment_quads, q0 + nq), segment = s0 / t.p.segment_quads;
      for (int panel = 0; panel < t.panels; ++panel) {
        int32_t lanes[kQuadBytes] = {};  // [output][j]
        for (int64_t q = s0; q < s1; ++q) {
          const int8_t* wq = t.w + panel * t.panel_stride + q * kQuadBytes;
          int32_t xq[kQuadBytes];
          for (int64_t i = 0; i < kQuadBytes; ++i) xq[i] = xr[4 * q + i % 4];
          for (int64_t i = 0; i < kQuadBytes; ++i) lanes[i] += xq[i] * wq[i];
        }
        const float* sw = t.segment_scales(segment, panel);
        for (int64_t c = 0; c < kLinearPanel; ++c) {
          const int32_t sum = lanes[4 * c] + lanes[4 * c + 1] + lanes[4 * c + 2] + lanes[4 * c + 3];
          const int64_t o = panel * kLinearPanel + c;
          part[o] = std::fma(static_cast<float>(sum - z * t.column_sum(segment, o)), sw[c], part[o]);
        }
      }
    }
    if (!last) {
      std::memcpy(t.y + r * t.ldy, part, static_cast<size_t>(t.width) * sizeof(float));
      continue;
    }
    const float s = t.row_scale(row);
    for (int64_t c = 0; c < std::min(outputs, t.width); ++c) t.y[r * t.ldy + c] = std::fma(part[c], s, t.bias != nullptr ? t.bias[c] : 0.0f);
  }
}

#if defined(LOOPVLA_AVX512_VNNI)
__mmask16 lane_mask(int64_t cols, int v) {
  const int64_t n = cols - v * 16;
  return n >= 16 ? __mmask16(0xffff) : n <= 0 ? __mmask16(0) : static_cast<__mmask16>((1u << n) - 1);
}

// acc + the dot products of a's u8 and b's s8 quads (VPDPBUSD). Inline assembly ties acc to one
// register: with the intrinsic GCC 12 copied every accumulator through a second register and the
// stack on each step (half the throughput).
inline __m512i dpbusd(__m512i acc, __m512i a, __m512i b) {
  asm("vpdpbusd {%2, %1, %0|%0, %1, %2}" : "+v"(acc) : "v"(a), "v"(b));  // (AT&T | Intel syntax)
  return acc;
}

// One segment's s32 sums (quads [q0, q1)) for 6 rows x P panels: 2 zmm of 16 outputs x 4 inputs
// per panel and quad, 24 zmm accumulators. Nothing else is live in the loop, so the accumulators,
// the weight vectors and the broadcast x stay in the 32 registers (with the f32 partial sums live
// as well, GCC spilled accumulators in the loop: half the throughput).
template <int P>
[[gnu::always_inline]] inline void vnni_segment(const int8_t* w, int64_t panel_stride, const std::byte* x, int64_t x_stride, int64_t q0,
                                                int64_t q1, __m512i (&acc)[kTileRows][2 * P]) {
  constexpr int V = 2 * P;
#pragma GCC unroll 8
  for (int r = 0; r < kTileRows; ++r) {
#pragma GCC unroll 8
    for (int v = 0; v < V; ++v) acc[r][v] = _mm512_setzero_si512();
  }
  for (int64_t q = q0; q < q1; ++q) {
    __m512i b[V];
#pragma GCC unroll 8
    for (int v = 0; v < V; ++v) b[v] = _mm512_loadu_si512(w + (v / 2) * panel_stride + q * kQuadBytes + (v % 2) * 64);
#pragma GCC unroll 8
    for (int r = 0; r < kTileRows; ++r) {
      const __m512i a = _mm512_set1_epi32(load_at<int32_t>(x + r * x_stride + 4 * q));
#pragma GCC unroll 8
      for (int v = 0; v < V; ++v) acc[r][v] = dpbusd(acc[r][v], a, b[v]);
    }
  }
}

// part[r] = fma(float(acc[r] - z[r] * column sums), scales, part[r]) for one segment.
template <int P>
[[gnu::always_inline]] inline void fold_segment(const Tile& t, const __m512i (&acc)[kTileRows][2 * P], int64_t segment, int64_t row0,
                                                float (&part)[kTileRows][kTileOutputs]) {
  constexpr int V = 2 * P;
  // (the maskz forms: GCC 12 warns falsely about the plain ones' undefined sources)
  constexpr __mmask16 all = 0xffff;
  __m512i sums[V];
  __m512 sums_f[V], scales[V];
  for (int v = 0; v < V; ++v) {
    sums[v] = _mm512_loadu_si512(t.column_sums + (segment * kTileOutputs + v * 16) * 4);
    sums_f[v] = _mm512_maskz_cvtepi32_ps(all, sums[v]);
    scales[v] = _mm512_loadu_ps(t.segment_scales(segment, v / 2) + (v % 2) * 16);
  }
  const bool float_exact = t.p.float_exact();
#pragma GCC unroll 8
  for (int r = 0; r < kTileRows; ++r) {
    const int32_t z = t.row_zero(row0 + r);
    const __m512i zi = _mm512_set1_epi32(z);
    const __m512 zf = _mm512_set1_ps(static_cast<float>(z));
#pragma GCC unroll 8
    for (int v = 0; v < V; ++v) {
      const __m512 exact = float_exact ? _mm512_fnmadd_ps(zf, sums_f[v], _mm512_maskz_cvtepi32_ps(all, acc[r][v]))
                                       : _mm512_maskz_cvtepi32_ps(all, _mm512_sub_epi32(acc[r][v], _mm512_mullo_epi32(zi, sums[v])));
      _mm512_store_ps(part[r] + v * 16, _mm512_fmadd_ps(exact, scales[v], _mm512_load_ps(part[r] + v * 16)));
    }
  }
}

// The VPDPBUSD register tile: per segment the s32 sums in registers (vnni_segment), then folded
// into the f32 partial sums `part` (L1; loaded from y unless `first`, stored back unless `last`).
template <int P>
void vnni_tile(const Tile& t, int64_t q0, int64_t nq, bool first, bool last, int64_t row0, int rows) {
  constexpr int V = 2 * P;
  __mmask16 mask[V];
  for (int v = 0; v < V; ++v) mask[v] = lane_mask(t.width, v);
  alignas(64) float part[kTileRows][kTileOutputs];
  for (int r = 0; r < kTileRows; ++r) {
    for (int v = 0; v < V; ++v) {
      const __m512 p = (first || r >= rows) ? _mm512_setzero_ps() : _mm512_maskz_loadu_ps(mask[v], t.y + r * t.ldy + v * 16);
      _mm512_store_ps(part[r] + v * 16, p);
    }
  }
  const std::byte* x = t.qx.codes + row0 * t.qx.stride;
  for (int64_t s0 = q0; s0 < q0 + nq; s0 += t.p.segment_quads) {
    const int64_t s1 = std::min(s0 + t.p.segment_quads, q0 + nq), segment = s0 / t.p.segment_quads;
    __m512i acc[kTileRows][V];
    vnni_segment<P>(t.w, t.panel_stride, x, t.qx.stride, s0, s1, acc);
    fold_segment<P>(t, acc, segment, row0, part);
  }
  for (int r = 0; r < rows; ++r) {
    const __m512 s = _mm512_set1_ps(t.row_scale(row0 + r));
    for (int v = 0; v < V; ++v) {
      __m512 out = _mm512_load_ps(part[r] + v * 16);
      if (last) out = _mm512_fmadd_ps(out, s, t.bias != nullptr ? _mm512_maskz_loadu_ps(mask[v], t.bias + v * 16) : _mm512_setzero_ps());
      _mm512_mask_storeu_ps(t.y + r * t.ldy + v * 16, mask[v], out);
    }
  }
}
constexpr bool kUsesVnni = true;
#else
constexpr bool kUsesVnni = false;
#endif

void run_tile(const Tile& t, int64_t q0, int64_t nq, bool first, bool last, int64_t row0, int rows) {
#if defined(LOOPVLA_AVX512_VNNI)
  if (t.panels == kTilePanels) return vnni_tile<kTilePanels>(t, q0, nq, first, last, row0, rows);
  return vnni_tile<1>(t, q0, nq, first, last, row0, rows);
#else
  portable_tile(t, q0, nq, first, last, row0, rows);
#endif
}

// Expands n bytes of int4 codes into 2n s8 codes, each byte into two signed nibbles (low first).
void unpack_int4(const uint8_t* src, int64_t n, int8_t* dst) {
  int64_t m = 0;
#if defined(__AVX512F__) && defined(__AVX512BW__)
  // 32 bytes at a time: each widened to a 16-bit word whose low byte gets the low nibble and
  // high byte the high one (little-endian: dst[2m], dst[2m + 1]), then signed as below.
  const __m512i low = _mm512_set1_epi16(0x000f), high = _mm512_set1_epi16(0x0f00), eight = _mm512_set1_epi8(8);
  for (; m + 32 <= n; m += 32) {
    const __m512i w = _mm512_cvtepu8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(src + m)));
    const __m512i nibbles = _mm512_or_si512(_mm512_and_si512(w, low), _mm512_and_si512(_mm512_slli_epi16(w, 4), high));
    _mm512_storeu_si512(dst + 2 * m, _mm512_sub_epi8(_mm512_xor_si512(nibbles, eight), eight));
  }
#endif
  for (; m < n; ++m) {
    const int lo = src[m] & 0xf, hi = src[m] >> 4;
    dst[2 * m] = static_cast<int8_t>((lo ^ 8) - 8);
    dst[2 * m + 1] = static_cast<int8_t>((hi ^ 8) - 8);
  }
}

// The tile's codes as s8: int8 in place; int4 expanded into `scratch`.
const int8_t* tile_codes(const Problem& p, const gemm::ColumnTile& c, std::byte* scratch) {
  const int64_t panel_bytes = p.quads * kQuadBytes;
  if (p.q.bits == 8) return reinterpret_cast<const int8_t*>(p.q.codes) + c.panel * panel_bytes;
  auto* dst = reinterpret_cast<int8_t*>(scratch);
  unpack_int4(p.q.codes + c.panel * panel_bytes / 2, c.panels * panel_bytes / 2, dst);
  return dst;
}

// Column sums [segment][64] of the tile's codes into `out` (int32): per output the sum of its
// codes over the segment (absent panels: 0). On VNNI, VPDPBUSD with u8 ones sums each output's
// quad in its lane (the same exact integers), two quads in flight.
void column_sums(const Problem& p, const int8_t* w, int panels, std::byte* out) {
  for (int64_t segment = 0; segment < p.segments(); ++segment) {
    const int64_t s0 = segment * p.segment_quads, s1 = std::min(s0 + p.segment_quads, p.quads);
    for (int panel = 0; panel < kTilePanels; ++panel) {
      std::byte* sums = out + (segment * kTileOutputs + panel * kLinearPanel) * 4;
      const int8_t* wp = w + panel * p.quads * kQuadBytes;
      if (panel >= panels) {
        std::memset(sums, 0, kLinearPanel * 4);
        continue;
      }
#if defined(LOOPVLA_AVX512_VNNI)
      const __m512i ones = _mm512_set1_epi8(1);
      __m512i acc[4] = {_mm512_setzero_si512(), _mm512_setzero_si512(), _mm512_setzero_si512(), _mm512_setzero_si512()};
      for (int64_t q = s0; q < s1; ++q) {
        const int odd = static_cast<int>(q & 1) * 2;
        acc[odd] = dpbusd(acc[odd], ones, _mm512_loadu_si512(wp + q * kQuadBytes));
        acc[odd + 1] = dpbusd(acc[odd + 1], ones, _mm512_loadu_si512(wp + q * kQuadBytes + 64));
      }
      _mm512_storeu_si512(sums, _mm512_add_epi32(acc[0], acc[2]));
      _mm512_storeu_si512(sums + 64, _mm512_add_epi32(acc[1], acc[3]));
#else
      int32_t lanes[kQuadBytes] = {};
      for (int64_t q = s0; q < s1; ++q) {
        for (int64_t i = 0; i < kQuadBytes; ++i) lanes[i] += wp[q * kQuadBytes + i];
      }
      for (int64_t c = 0; c < kLinearPanel; ++c) store_at(sums + c * 4, lanes[4 * c] + lanes[4 * c + 1] + lanes[4 * c + 2] + lanes[4 * c + 3]);
#endif
    }
  }
}

// Column tile ct for the rows of qx (y: those rows' outputs); tile_scratch: tile_scratch_bytes().
void column_tile(const Problem& p, const QuantizedX& qx, int64_t valid_rows, int64_t ct, const float* bias, float* y, std::byte* tile_scratch) {
  const gemm::ColumnTile c = gemm::column_tile_at(ct, kTilePanels, p.out);
  const int8_t* w = tile_codes(p, c, tile_scratch);
  std::byte* sums = tile_scratch + p.unpacked_bytes();
  column_sums(p, w, c.panels, sums);
  const Tile t{p, w, p.quads * kQuadBytes, sums, p.q.scales + c.panel * p.groups() * kLinearPanel, c.panels, c.width,
               qx, y + c.col, p.out, bias != nullptr ? bias + c.col : nullptr};
  const int64_t tiles = (valid_rows + kTileRows - 1) / kTileRows;
  gemm::for_each_block(p.quads, kBlockQuads, tiles, [&](int64_t q0, int64_t nq, bool first, bool last, int64_t tile) {
    const int64_t row0 = tile * kTileRows;
    Tile at = t;
    at.y = t.y + row0 * p.out;
    run_tile(at, q0, nq, first, last, row0, static_cast<int>(std::min<int64_t>(kTileRows, valid_rows - row0)));
  });
}

// Single-threaded: the panel scratch holds one column tile's working bytes and as many rows of
// quantized x as fit (a multiple of 6; at least 48 by quantized_panel_scratch_floats' sizing).
void linear_int8(const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out, const float* bias, float* y) {
  const Problem p = problem(q, in, out);
  auto* scratch = reinterpret_cast<std::byte*>(q.panel_scratch);
  const int64_t tile_bytes = p.tile_scratch_bytes();
  const int64_t left = quantized_panel_scratch_floats(in) * static_cast<int64_t>(sizeof(float)) - tile_bytes;
  const int64_t block_rows = left / QuantizedX::bytes(kTileRows, in) * kTileRows;
  for (int64_t first = 0; first < rows; first += block_rows) {
    const int64_t valid = std::min(block_rows, rows - first);
    const QuantizedX qx{scratch + tile_bytes, quantized_quads(in) * 4, round_up_rows(valid)};
    quantize_rows(x + first * in, valid, in, 0, qx.rows, qx);
    for (int64_t ct = 0; ct < gemm::column_tile_count(out, kTilePanels); ++ct) column_tile(p, qx, valid, ct, bias, y + first * out, scratch);
  }
}

// Threaded: x quantized once into the context's scratch (all threads, by row tiles), then column
// tiles split between threads, each with its own tile scratch past linear_context_scratch_floats'
// first part.
void linear_int8_threaded(const ExecContext& c, const float* x, int64_t rows, int64_t in, const QuantizedPanels& q, int64_t out,
                          const float* bias, float* y) {
  const Problem p = problem(q, in, out);
  ThreadPool* pool = gemm::pool_for(c, rows, in, out);
  const QuantizedX qx{reinterpret_cast<std::byte*>(c.scratch), quantized_quads(in) * 4, round_up_rows(rows)};
  parallel_for(pool, qx.rows / kTileRows, [&](int64_t begin, int64_t end, int) {
    quantize_rows(x, rows, in, begin * kTileRows, end * kTileRows, qx);
  });
  float* const tile_scratch = c.scratch + round_up_rows(rows) * (in + 4);
  parallel_for(pool, gemm::column_tile_count(out, kTilePanels), [&](int64_t begin, int64_t end, int thread) {
    auto* mine = reinterpret_cast<std::byte*>(tile_scratch + thread * quantized_panel_scratch_floats(in));
    for (int64_t ct = begin; ct < end; ++ct) column_tile(p, qx, rows, ct, bias, y, mine);
  });
}

}  // namespace int8_gemm
}  // namespace
}  // namespace loopvla::kernels::LOOPVLA_ISA_NAMESPACE

#undef LOOPVLA_AVX512_VNNI
