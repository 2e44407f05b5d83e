#include "importer/decoder_graph.h"

#include <cmath>

#include "importer/vision_graph.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

Attributes rope_attributes(const RopeConfig& rope) {
  Attributes a = {{"theta", rope.theta}, {"rope_type", rope.type}};
  if (rope.type != "default") a["factor"] = rope.factor;
  if (rope.type == "llama3") {
    a["low_freq_factor"] = rope.low_freq_factor;
    a["high_freq_factor"] = rope.high_freq_factor;
    a["original_max_positions"] = static_cast<double>(rope.original_max_positions);
  }
  if (!rope.mrope_section.empty()) {
    a["mrope_section"] = rope.mrope_section;
    a["mrope_interleaved"] = static_cast<int64_t>(rope.mrope_interleaved);
  }
  return a;
}

OpKind activation_op(Activation a) {
  switch (a) {
    case Activation::kSilu: return OpKind::kSilu;
    case Activation::kGelu: return OpKind::kGelu;
    case Activation::kGeluTanh: return OpKind::kGeluTanh;
  }
  return OpKind::kSilu;
}

// A projection with an optional bias, named "<label>.<short>".
ValueId projection(GraphBuilder& b, ValueId x, const std::string& prefix, const std::string& proj, bool bias,
                   const std::string& name) {
  return b.linear(x, b.weight(prefix + proj + ".weight"), bias ? b.weight(prefix + proj + ".bias") : kNoValue, name);
}

// The image rows of the embedding: the tower's embeds replace the image-pad rows in order.
struct VisualPlacement {
  ValueId rows = kNoValue;  // i64[tokens]: where input_ids hold the image token
  std::vector<ValueId> deepstack;
};

VisualPlacement place_images(GraphBuilder& b, const DecoderCheckpoint& ckpt, const std::vector<ImageGrid>& grids, ValueId ids, ValueId& h) {
  const ModelConfig& m = ckpt.config;
  if (!m.vision || !m.image_token_id) throw InputError(ckpt.directory + ": images given to a model without a vision tower");
  const VisionConfig& v = *m.vision;
  if (v.out_hidden_size != m.decoder.hidden_size) {
    throw InputError(ckpt.directory + ": vision_config.out_hidden_size " + std::to_string(v.out_hidden_size) + " differs from the decoder's hidden size " + std::to_string(m.decoder.hidden_size));
  }
  if (static_cast<int64_t>(v.deepstack_visual_indexes.size()) > m.decoder.num_layers) {
    throw InputError(ckpt.directory + ": " + std::to_string(v.deepstack_visual_indexes.size()) + " DeepStack levels but only " + std::to_string(m.decoder.num_layers) + " decoder layers");
  }
  add_vision_weights(b.graph(), ckpt);
  int64_t patches = 0;
  for (const ImageGrid& g : grids) patches += g.t * g.h * g.w;
  const ValueId pixels = b.input("pixel_values", {DType::kF32, {patches, v.patch_values()}});
  const VisionTower tower = build_vision_tower(b, v, grids, pixels);
  Graph& g = b.graph();
  g.outputs().emplace_back("image_embeds", tower.image_embeds);
  if (!tower.deepstack.empty()) g.outputs().emplace_back("deepstack_embeds", b.op(OpKind::kStack, tower.deepstack, {}, "vision.deepstack"));
  const int64_t tokens = g.node(tower.image_embeds).type.dims[0];
  VisualPlacement placed{b.op(OpKind::kTokenPositions, {ids}, {{"token_ids", std::vector<int64_t>{*m.image_token_id}}, {"count", tokens}}, "embed.visual_positions"),
                         tower.deepstack};
  h = b.op(OpKind::kScatterRows, {h, tower.image_embeds, placed.rows}, {}, "embed.visual");
  return placed;
}

// hidden[image rows] += deepstack level `layer`, named inside the layer so it moves with it.
ValueId add_deepstack(GraphBuilder& b, const VisualPlacement& placed, int64_t layer, ValueId h) {
  const std::string label = "layers." + std::to_string(layer);
  b.graph().node(h).attrs.erase("mark");
  const ValueId rows = b.op(OpKind::kGatherRows, {h, placed.rows}, {}, label + ".deepstack.gather");
  const ValueId sum = b.add(rows, placed.deepstack[static_cast<size_t>(layer)], label + ".deepstack.add");
  const ValueId out = b.op(OpKind::kScatterRows, {h, sum, placed.rows}, {}, label + ".deepstack.out");
  b.mark(out, label);
  return out;
}

}  // namespace

void add_checkpoint_weights(Graph& graph, const DecoderCheckpoint& checkpoint) {
  for (const auto& [name, ref] : checkpoint.weights) {
    graph.add_weight(name, WeightRef{ref.info->dtype, ref.info->shape, ref.bytes(), &ref.file->mapping()});
  }
}

ValueId build_decoder_layer(GraphBuilder& b, const DecoderConfig& c, int64_t index, ValueId h, ValueId positions,
                            const std::string& label) {
  const std::string p = "model.layers." + std::to_string(index) + ".";
  const std::string attn = label + ".attn";
  const double eps = c.rms_norm_eps;

  const ValueId x = b.rms_norm(h, b.weight(p + "input_layernorm.weight"), eps, label + ".attn_norm");
  ValueId q = b.reshape(projection(b, x, p, "self_attn.q_proj", c.qkv_bias, attn + ".q"), {kSeqDim, c.num_heads, c.head_dim}, attn + ".q_heads");
  ValueId k = b.reshape(projection(b, x, p, "self_attn.k_proj", c.qkv_bias, attn + ".k"), {kSeqDim, c.num_kv_heads, c.head_dim}, attn + ".k_heads");
  const ValueId v = b.reshape(projection(b, x, p, "self_attn.v_proj", c.qkv_bias, attn + ".v"), {kSeqDim, c.num_kv_heads, c.head_dim}, attn + ".v_heads");
  if (c.qk_norm) {
    q = b.rms_norm(q, b.weight(p + "self_attn.q_norm.weight"), eps, attn + ".q_norm");
    k = b.rms_norm(k, b.weight(p + "self_attn.k_norm.weight"), eps, attn + ".k_norm");
  }
  q = b.op(OpKind::kRope, {q, positions}, rope_attributes(c.rope), attn + ".q_rope");
  k = b.op(OpKind::kRope, {k, positions}, rope_attributes(c.rope), attn + ".k_rope");
  const double scale = 1.0 / std::sqrt(static_cast<double>(c.head_dim));
  const ValueId heads = b.op(OpKind::kAttention, {q, k, v}, {{"scale", scale}, {"mask", std::string("causal")}}, attn + ".sdpa");
  const ValueId merged = b.reshape(heads, {kSeqDim, c.num_heads * c.head_dim}, attn + ".merge");
  const ValueId o = projection(b, merged, p, "self_attn.o_proj", c.o_bias, attn + ".o");
  h = b.add(h, o, label + ".attn_residual");

  const std::string mlp = label + ".mlp";
  const ValueId y = b.rms_norm(h, b.weight(p + "post_attention_layernorm.weight"), eps, label + ".mlp_norm");
  const ValueId gate = projection(b, y, p, "mlp.gate_proj", c.mlp_bias, mlp + ".gate");
  const ValueId up = projection(b, y, p, "mlp.up_proj", c.mlp_bias, mlp + ".up");
  const ValueId act = b.op(activation_op(c.activation), {gate}, {}, mlp + ".act");
  const ValueId down = projection(b, b.mul(act, up, mlp + ".gated"), p, "mlp.down_proj", c.mlp_bias, mlp + ".down");
  const ValueId out = b.add(h, down, label + ".out");
  b.mark(out, label);
  return out;
}

Graph build_decoder_graph(std::shared_ptr<const DecoderCheckpoint> checkpoint, const DecoderGraphOptions& options) {
  const DecoderConfig& c = checkpoint->config.decoder;
  Graph g;
  g.set_seq_bound(options.seq_bound > 0 ? options.seq_bound : c.max_positions);
  add_checkpoint_weights(g, *checkpoint);
  g.attrs()["architecture"] = std::string(architecture_name(c.architecture));
  if (checkpoint->config.image_token_id) g.attrs()["image_token_id"] = *checkpoint->config.image_token_id;
  if (checkpoint->config.vision) g.attrs()["spatial_merge_size"] = checkpoint->config.vision->spatial_merge_size;

  GraphBuilder b(g);
  const ValueId ids = b.input("input_ids", {DType::kI64, {kSeqDim}});
  const bool multi = !c.rope.mrope_section.empty();
  const ValueId positions = b.input("position_ids", {DType::kI64, multi ? std::vector<int64_t>{3, kSeqDim} : std::vector<int64_t>{kSeqDim}});
  ValueId h = b.embed(b.weight("model.embed_tokens.weight"), ids, "embed");
  VisualPlacement placed;
  if (!options.image_grids.empty()) {
    placed = place_images(b, *checkpoint, options.image_grids, ids, h);
    g.attrs()["image_grids"] = grid_attribute(options.image_grids, checkpoint->config.vision->spatial_merge_size);
  }
  for (int64_t layer = 0; layer < c.num_layers; ++layer) {
    h = build_decoder_layer(b, c, layer, h, positions, "layers." + std::to_string(layer));
    if (layer < static_cast<int64_t>(placed.deepstack.size())) h = add_deepstack(b, placed, layer, h);
  }
  const ValueId hidden = b.rms_norm(h, b.weight("model.norm.weight"), c.rms_norm_eps, "final_norm");
  g.outputs().emplace_back("hidden_states", hidden);
  if (options.logits) {
    const std::string head = c.tie_word_embeddings ? "model.embed_tokens.weight" : "lm_head.weight";
    g.outputs().emplace_back("logits", b.linear(hidden, b.weight(head), kNoValue, "lm_head"));
  }
  g.keep_alive(checkpoint);
  return g;
}

}  // namespace loopvla
