// The graph passes, each a function Graph& -> void.
#pragma once

#include <optional>

#include "graph/ir.h"
#include "graph/rewrite.h"

namespace loopvla {

// Removes nodes whose values reach no output (inputs stay: they are the model's interface), and
// weights no node uses any more from the weight table.
void eliminate_dead_code(Graph& graph);

// q/k/v projections of one input -> one linear with stacked weights, then column slices. The
// pattern: the three linears feeding an attention's q, k and v operands, each through per-head
// reshape / rms_norm / rope nodes.
struct QkvProjections {
  ValueId attention, q, k, v;
};
std::optional<QkvProjections> qkv_projections_of(const Graph& graph, ValueId attention);
// Legal when the projections read one input, have constant weights (and biases, all or none) of
// one dtype, and each projection and per-head node on the way is read only by the next one.
bool qkv_fusion_legal(const Graph& graph, const Users& users, const QkvProjections& projections);
void fuse_qkv(Graph& graph);

// silu(gate(x)) * up(x) -> gate_up_swiglu(x) with stacked weights.
struct GateUpProjections {
  ValueId mul, act, gate, up;
};
std::optional<GateUpProjections> gate_up_projections_of(const Graph& graph, ValueId mul);
// Legal when gate and up stack (as for q/k/v) and the gate, its activation and up are read only
// by the SwiGLU product.
bool gate_up_fusion_legal(const Graph& graph, const Users& users, const GateUpProjections& projections);
void fuse_gate_up(Graph& graph);
// Residual add + RMSNorm into add_rms_norm + fused_norm (passes/fusion_norm.cpp). Legal when the
// add has no broadcast and is f32, and the norm reads it with a constant gain.
bool add_norm_fusion_legal(const Graph& graph, ValueId add, ValueId norm);
void fuse_add_rms_norm(Graph& graph);

// RMSNorm gains folded into the following linear weights where every user is such a linear.
void fold_norm_gamma(Graph& graph);
// RoPE cos/sin tables and loop-index encodings become constant tables (bit-identical results).
void fold_constants(Graph& graph);
// The vision tower's grid-only values as constants (its grids are fixed in the graph): each
// vision_pos_embed becomes its resampled table [patches, D], each vision_rope reads cos / sin
// tables [patches, head_dim/2] (one pair per distinct grids, theta and head_dim). Computed by the
// kernels the ops run, so results are bit-identical. Codegen runs it; the interpreter runs both forms.
void fold_vision_constants(Graph& graph);
// Identical nodes (kind, operands, attributes, type) in one block computed once.
void eliminate_common_subexpressions(Graph& graph);

// Weight-only quantization of the decoder layers' linear weights (model.layers.*), embeddings and
// heads kept in float unless their names match `include`; with `tower`, also the Qwen3-VL vision
// tower's (model.visual.*: patch embedding, blocks, mergers). int8: symmetric per output channel;
// int4: symmetric per group of `group` inputs. Weights matching `keep_f32` stay float.
// Activations a quantized linear multiplies its weight by, gathered on a calibration set: rows of
// the linear's input, [samples, in] row-major.
struct Activations {
  std::vector<float> rows;
  int64_t samples = 0;
};

struct QuantizeOptions {
  std::string format = "none";  // none | int8 | int4
  int64_t group = 32;
  std::string keep_f32;          // substring; empty keeps nothing extra
  std::string include = "model.layers.";
  bool tower = false;  // optimize --quantize-tower
  // Weights (by name) with activations are calibrated (passes/calibrate.h), the rest rounded to
  // nearest.
  const std::map<std::string, Activations>* calibration = nullptr;
};
// The linears (and fused projections) quantize_weights would quantize.
std::vector<ValueId> quantizable_linears(Graph& graph, const QuantizeOptions& options);
void quantize_weights(Graph& graph, const QuantizeOptions& options);

}  // namespace loopvla
