// The op kinds of the IR. Their names, arities, attributes and traits are rows of the op table
// (graph/ops.cpp), kept in enum order by a static_assert.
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
  kAdd,        // elementwise; b may also be a trailing-dims vector broadcast over a
  kMul,        // elementwise, same shapes
  kLayerNorm,  // (x[...,D], gamma[D], beta[D]) {eps}
  kRelu,
  kSigmoid,
  kSilu,
  kGelu,       // exact (erf)
  kGeluTanh,   // tanh approximation
  kReshape,    // {shape}: same element count; -1 is the sequence dim S
  kRope,       // (x[S,heads,D], positions[S] or [3,S]) {theta, scaling, mrope_section} rotate-half RoPE
  kAttention,  // (q[Sq,Hq,D], k[Sk,Hkv,D], v[Sk,Hkv,Dv] [, token_types[S]]) {scale, mask, action_bidirectional}
               //   -> [Sq,Hq,Dv]; GQA when Hq > Hkv; mask causal | structured (LoopVLA's M) | none
  // LoopVLA token placement and heads
  kTokenPositions,    // (ids[S]) {token_ids, count} -> i64[count]: where ids hold any of token_ids, in order
  kTokenTypes,        // (ids[S]) {action_ids, sufficiency_ids} -> i64[S]: 0 context, 1 action, 2 sufficiency
  kGatherRows,        // (x[S,H], rows[K]) -> [K,H]
  kScatterRows,       // (base[S,H], values[K,H], rows[K]) -> base with rows replaced
  kMeanRows,          // (x[K,H]) -> [H]
  kSliceRows,         // (x[K,H]) {start, count} -> [count,H]
  // Created by optimization passes
  kSliceCols,         // (x[...,D]) {start, count} -> [...,count]
  kGateUpSwiglu,      // (x[...,K], w[2F,K] [, b[2F]]) -> silu(x w_gate^T) * (x w_up^T): [...,F]; rows 0..F-1 gate
  kDequantize,        // (payload, scale) {format = int8 | int4, group} -> f32 weight [N,K]
  kLoopIndexEncoding, // (index[]) {dim, base} -> [dim]: sinusoidal PE of iteration n = index + 1
  kSelectRow,         // (stack[N,...], iteration[]) -> [...]: row iteration-1 (1-based)
  kAddRmsNorm,        // (a, b, gamma[D]) {eps} -> a + b; with its fused_norm, rms_norm(a + b) in the same pass
  kFusedNorm,         // (add_rms_norm) -> the normalized rows that add_rms_norm computed
  // The Qwen3-VL vision tower (grids: flattened (t, h, w) per image, in patches; merge: spatial merge)
  kVisionPosEmbed,    // (table[N,D]) {grids, merge} -> [patches,D]: the learned sqrt(N) x sqrt(N) grid bilinearly
                      //   resampled (align corners) to each image, in merge-block order, repeated over t
  kVisionRope,        // (x[patches,heads,hd] [, cos, sin [patches,hd/2]]) {grids, merge, theta} -> 2-D rotate-half
                      //   RoPE: (row, col) angles; cos/sin: those angles folded into constants (codegen)
  kSegmentAttention,  // (q[R,H,D], k[R,H,D], v[R,H,D]) {scale, segments} -> [R,H,D]: bidirectional attention
                      //   within each run of `segments` rows (one frame of one image), none across
  kStack,             // (x0, x1, ...) same types -> [n, ...x0]
  // Structure
  kLoop,       // region op: (initial carried values) {bound, carried [, recipe, halting_index]}: the body
               //   runs `bound` times, or until the halting recipe stops it (s = yield operand halting_index)
  kLoopResult, // (loop) {index}: a final carried value, or (index >= carried) a per-iteration yield
               //   stacked over iterations: declared [bound, ...]; at run time one row per iteration run
  kLoopHalting,// (loop) {field}: p f32[N], remaining f32[N+1], selected_iteration i64[], iterations_run i64[]
  kYield,      // region terminator: the carried values for the next iteration
  kCount
};

// Printed names and the other per-op facts live in the op table (graph/ops.h), one row per kind.
std::string_view op_kind_name(OpKind kind);
std::optional<OpKind> parse_op_kind(std::string_view name);

}  // namespace loopvla
