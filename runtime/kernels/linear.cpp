// The linear entry points and the weight packings they read. Fast paths go through the active ISA
// path's table (isa.cpp): the f32 GEMM (gemm_f32.inc), the int8 x int8 GEMM for quantized weights
// (gemm_int8.inc) and the bf16 GEMM (gemm_bf16.inc); the reference multiplies the plain weights
// with double accumulation.
#include <algorithm>

#include "runtime/kernels/internal.h"

namespace loopvla::kernels {

void pack_linear_weights(const float* w, int64_t out, int64_t in, float* packed) {
  for (int64_t first = 0; first < out; first += kLinearPanel) {
    float* panel = packed + first * in;
    for (int64_t k = 0; k < in; ++k) {
      for (int64_t c = 0; c < kLinearPanel; ++c) panel[k * kLinearPanel + c] = first + c < out ? w[(first + c) * in + k] : 0.0f;
    }
  }
}

namespace {

// The signed code of weight (o, k) in the quantize pass's payload (int8: a byte; int4: a nibble).
uint8_t payload_code(const uint8_t* payload, int64_t o, int64_t k, int64_t in, int bits) {
  if (bits == 8) return payload[o * in + k];
  const uint8_t byte = payload[(o * in + k) / 2];
  return static_cast<uint8_t>(k % 2 == 0 ? byte & 0xf : byte >> 4);
}

}  // namespace

void pack_quantized_linear(const uint8_t* payload, const float* scale, int64_t out, int64_t in, int bits, int64_t group, uint8_t* codes,
                           float* scales) {
  const int64_t groups = in / group, quads = quantized_quads(in);
  const int64_t panels = (out + kLinearPanel - 1) / kLinearPanel;
  if (codes != nullptr) std::fill(codes, codes + quantized_panel_code_bytes(out, in, bits), uint8_t{0});
  for (int64_t panel = 0; panel < panels; ++panel) {
    for (int64_t c = 0; c < kLinearPanel; ++c) {
      const int64_t o = panel * kLinearPanel + c;
      if (scales != nullptr) {
        for (int64_t g = 0; g < groups; ++g) scales[(panel * groups + g) * kLinearPanel + c] = o < out ? scale[o * groups + g] : 0.0f;
      }
      if (codes == nullptr || o >= out) continue;
      for (int64_t k = 0; k < in; ++k) {
        const int64_t e = ((panel * quads + k / 4) * kLinearPanel + c) * 4 + k % 4;  // the code's index in VNNI order
        const uint8_t code = payload_code(payload, o, k, in, bits);
        if (bits == 8) {
          codes[e] = code;
        } else {
          codes[e / 2] = static_cast<uint8_t>(codes[e / 2] | (e % 2 == 0 ? code : code << 4));
        }
      }
    }
  }
}

void quantize_activation_row(const float* x, int64_t in, uint8_t* q, float* scale, int32_t* zero) {
  fast_kernels().quantize_activation_row(x, in, q, scale, zero);
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y) {
  if (w.bf16 != nullptr) return reference::linear_bf16(x, rows, in, w.bf16, out, bias, y, 0, out);  // no scratch: the portable bf16 path
  if (w.packed_bf16_values != nullptr) {
    if (mode == Mode::kReference) return reference::linear_packed_bf16_values(x, rows, in, w.packed_bf16_values, out, bias, y);
    return fast_kernels().linear_packed_bf16_values(x, rows, in, w.packed_bf16_values, out, bias, y);
  }
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast_kernels().linear_int8(x, rows, in, w.quantized, out, bias, y);
  fast_kernels().linear_packed(x, rows, in, w.packed, out, bias, y);
}

void linear(Mode mode, const float* x, int64_t rows, int64_t in, const LinearWeights& w, int64_t out, const float* bias, float* y,
            const ExecContext& context) {
  if (w.bf16 != nullptr) return fast_kernels().linear_bf16(context, mode, x, rows, in, w.bf16, out, bias, y);
  if (w.packed_bf16_values != nullptr) {
    if (mode == Mode::kReference) return reference::linear_packed_bf16_values(x, rows, in, w.packed_bf16_values, out, bias, y);
    return fast_kernels().linear_packed_bf16_values_threaded(context, x, rows, in, w.packed_bf16_values, out, bias, y);
  }
  if (mode == Mode::kReference) return reference::linear(x, rows, in, w.plain, out, bias, y);
  if (w.quantized.bits != 0) return fast_kernels().linear_int8_threaded(context, x, rows, in, w.quantized, out, bias, y);
  fast_kernels().linear_packed_threaded(context, x, rows, in, w.packed, out, bias, y);
}

}  // namespace loopvla::kernels
