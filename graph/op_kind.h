// The op kinds of the IR and their printed names, kept in sync by a static_assert.
#pragma once

#include <cstdint>
#include <optional>
#include <string_view>

namespace loopvla {

enum class OpKind : uint8_t {
  // Leaves
  kInput,      // a named model input            {name}
  kWeight,     // a named constant (by reference) {name}
  kBlockArg,   // an argument of a region (loop-carried value, iteration index)
  // Token-level ops
  kEmbed,      // (table[V,H], ids[S]) -> [S,H]
  kRmsNorm,    // (x[...,D], gamma[D]) {eps} -> x / rms(x) * gamma over the last dim
  kLinear,     // (x[...,K], w[N,K] [, b[N]]) -> x w^T + b
  kAdd,        // elementwise, same shapes
  kMul,        // elementwise, same shapes
  kSilu,
  kGelu,       // exact (erf)
  kGeluTanh,   // tanh approximation
  kReshape,    // {shape}: same element count; -1 is the sequence dim S
  kRope,       // (x[S,heads,D], positions[S] or [3,S]) {theta, scaling, mrope_section} rotate-half RoPE
  kAttention,  // (q[S,Hq,D], k[S,Hkv,D], v[S,Hkv,D]) {scale, mask} -> [S,Hq,D]; GQA when Hq > Hkv
  // Structure
  kLoop,       // region op: (initial carried values) {bound}; body runs `bound` times
  kLoopResult, // (loop) {index}: one result of a loop
  kYield,      // region terminator: the carried values for the next iteration
  kCount
};

inline constexpr std::string_view kOpKindNames[] = {
    "input",  "weight", "block_arg", "embed",     "rms_norm",  "linear",  "add",
    "mul",    "silu",   "gelu",      "gelu_tanh", "reshape",   "rope",    "attention",
    "loop",   "loop_result", "yield"};
static_assert(std::size(kOpKindNames) == static_cast<size_t>(OpKind::kCount),
              "kOpKindNames must name every OpKind");

constexpr std::string_view op_kind_name(OpKind k) { return kOpKindNames[static_cast<size_t>(k)]; }

inline std::optional<OpKind> parse_op_kind(std::string_view name) {
  for (size_t i = 0; i < static_cast<size_t>(OpKind::kCount); ++i) {
    if (kOpKindNames[i] == name) return static_cast<OpKind>(i);
  }
  return std::nullopt;
}

}  // namespace loopvla
