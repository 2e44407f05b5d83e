#include "importer/vision_graph.h"

#include <cmath>

#include "importer/decoder_graph.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"

namespace loopvla {
namespace {

const std::string kPrefix = "model.visual.";

// A LayerNorm-fed two-layer MLP: the patch merger. Post-shuffle (DeepStack): norm over the
// merged [4D] rows; otherwise over [D] patches, then the shuffle.
ValueId patch_merger(GraphBuilder& b, const VisionConfig& c, ValueId x, const std::string& prefix, bool postshuffle, const std::string& label) {
  const int64_t patches = b.graph().node(x).type.dims[0];
  const int64_t unit = c.spatial_merge_size * c.spatial_merge_size;
  const std::vector<int64_t> merged = {patches / unit, c.hidden_size * unit};
  const auto norm = [&](ValueId v) {
    return b.op(OpKind::kLayerNorm, {v, b.weight(prefix + "norm.weight"), b.weight(prefix + "norm.bias")}, {{"eps", 1e-6}}, label + ".norm");
  };
  ValueId y = postshuffle ? norm(b.reshape(x, merged, label + ".shuffle")) : b.reshape(norm(x), merged, label + ".shuffle");
  y = b.linear(y, b.weight(prefix + "linear_fc1.weight"), b.weight(prefix + "linear_fc1.bias"), label + ".fc1");
  y = b.op(OpKind::kGelu, {y}, {}, label + ".act");  // nn.GELU(): exact erf
  return b.linear(y, b.weight(prefix + "linear_fc2.weight"), b.weight(prefix + "linear_fc2.bias"), label + ".fc2");
}

ValueId vision_block(GraphBuilder& b, const VisionConfig& c, const Attributes& grid_attrs, const std::vector<int64_t>& frames, ValueId x,
                     int64_t index) {
  const std::string p = kPrefix + "blocks." + std::to_string(index) + ".";
  const std::string label = "vision.blocks." + std::to_string(index);
  const int64_t patches = b.graph().node(x).type.dims[0], d = c.hidden_size, heads = c.num_heads, hd = c.head_dim();
  const auto norm = [&](ValueId v, const std::string& which) {
    return b.op(OpKind::kLayerNorm, {v, b.weight(p + which + ".weight"), b.weight(p + which + ".bias")}, {{"eps", 1e-6}}, label + "." + which);
  };
  const auto dense = [&](ValueId v, const std::string& which, const std::string& name) {
    return b.linear(v, b.weight(p + which + ".weight"), b.weight(p + which + ".bias"), label + "." + name);
  };
  // qkv rows are (3, heads, head_dim): q, k and v are column blocks of D.
  const ValueId qkv = dense(norm(x, "norm1"), "attn.qkv", "attn.qkv");
  const auto part = [&](int64_t i, const char* name) {
    const ValueId cols = b.op(OpKind::kSliceCols, {qkv}, {{"start", i * d}, {"count", d}}, label + ".attn." + name);
    return b.reshape(cols, {patches, heads, hd}, label + ".attn." + name + "_heads");
  };
  Attributes rope = grid_attrs;
  rope["theta"] = c.rope_theta;
  const ValueId q = b.op(OpKind::kVisionRope, {part(0, "q")}, rope, label + ".attn.q_rope");
  const ValueId k = b.op(OpKind::kVisionRope, {part(1, "k")}, rope, label + ".attn.k_rope");
  const ValueId v = part(2, "v");
  const double scale = 1.0 / std::sqrt(static_cast<double>(hd));
  const ValueId attn = b.op(OpKind::kSegmentAttention, {q, k, v}, {{"scale", scale}, {"segments", frames}}, label + ".attn.sdpa");
  const ValueId o = dense(b.reshape(attn, {patches, d}, label + ".attn.merge"), "attn.proj", "attn.proj");
  x = b.add(x, o, label + ".attn_residual");

  const OpKind act = c.activation == Activation::kGeluTanh ? OpKind::kGeluTanh : c.activation == Activation::kGelu ? OpKind::kGelu : OpKind::kSilu;
  const ValueId hidden = b.op(act, {dense(norm(x, "norm2"), "mlp.linear_fc1", "mlp.fc1")}, {}, label + ".mlp.act");
  const ValueId out = b.add(x, dense(hidden, "mlp.linear_fc2", "mlp.fc2"), label + ".out");
  b.mark(out, label);
  return out;
}

void add_spec(std::vector<TensorSpec>& specs, const std::string& suffix, std::vector<int64_t> shape) {
  TensorSpec s;
  s.name = s.hf_name = kPrefix + suffix;
  s.shape = std::move(shape);
  s.group = TensorGroup::kVision;
  specs.push_back(std::move(s));
}

void add_dense(std::vector<TensorSpec>& specs, const std::string& prefix, int64_t out, int64_t in) {
  add_spec(specs, prefix + ".weight", {out, in});
  add_spec(specs, prefix + ".bias", {out});
}

}  // namespace

std::vector<TensorSpec> vision_tensor_table(const VisionConfig& c) {
  const int64_t d = c.hidden_size, merged = d * c.spatial_merge_size * c.spatial_merge_size;
  std::vector<TensorSpec> specs;
  add_spec(specs, "patch_embed.proj.weight", {d, c.in_channels, c.temporal_patch_size, c.patch_size, c.patch_size});
  add_spec(specs, "patch_embed.proj.bias", {d});
  add_spec(specs, "pos_embed.weight", {c.num_position_embeddings, d});
  for (int64_t i = 0; i < c.depth; ++i) {
    const std::string p = "blocks." + std::to_string(i) + ".";
    add_dense(specs, p + "attn.qkv", 3 * d, d);
    add_dense(specs, p + "attn.proj", d, d);
    add_dense(specs, p + "mlp.linear_fc1", c.intermediate_size, d);
    add_dense(specs, p + "mlp.linear_fc2", d, c.intermediate_size);
    for (const char* norm : {"norm1", "norm2"}) {
      add_spec(specs, p + norm + ".weight", {d});
      add_spec(specs, p + norm + ".bias", {d});
    }
  }
  const auto merger = [&](const std::string& p, int64_t norm_width) {
    add_spec(specs, p + "norm.weight", {norm_width});
    add_spec(specs, p + "norm.bias", {norm_width});
    add_dense(specs, p + "linear_fc1", merged, merged);
    add_dense(specs, p + "linear_fc2", c.out_hidden_size, merged);
  };
  merger("merger.", d);
  for (size_t j = 0; j < c.deepstack_visual_indexes.size(); ++j) merger("deepstack_merger_list." + std::to_string(j) + ".", merged);
  return specs;
}

void add_vision_weights(Graph& graph, const DecoderCheckpoint& ckpt) {
  if (!ckpt.config.vision) throw InputError(ckpt.directory + ": images given to a model without a vision tower (no vision_config)");
  const VisionConfig& c = *ckpt.config.vision;
  for (const TensorSpec& spec : vision_tensor_table(c)) {
    const TensorRef* ref = ckpt.store.find(spec.hf_name);
    if (ref == nullptr) throw InputError(ckpt.directory + ": images given but the vision tower lacks tensor '" + spec.hf_name + "' (expected shape " + shape_string(spec.shape) + ")");
    if (ref->info->shape != spec.shape) {
      throw InputError(ref->file->path() + ": tensor '" + spec.hf_name + "' has shape " + shape_string(ref->info->shape) + " but vision_config implies " + shape_string(spec.shape));
    }
    if (!is_float_dtype(ref->info->dtype)) throw InputError(ref->file->path() + ": tensor '" + spec.hf_name + "' must be floating point");
    std::vector<int64_t> shape = spec.shape;
    if (shape.size() == 5) shape = {c.hidden_size, c.patch_values()};  // the Conv3d as a linear over one row
    graph.add_weight(spec.name, WeightRef{ref->info->dtype, shape, ref->bytes(), &ref->file->mapping()});
  }
}

std::vector<int64_t> grid_attribute(std::span<const ImageGrid> grids, int64_t merge) {
  std::vector<int64_t> flat;
  for (size_t i = 0; i < grids.size(); ++i) {
    const ImageGrid& g = grids[i];
    if (g.t < 1 || g.h < 1 || g.w < 1) throw InputError("image_grid_thw row " + std::to_string(i) + " must hold positive t, h, w");
    if (g.h % merge != 0 || g.w % merge != 0) {
      throw InputError("image_grid_thw row " + std::to_string(i) + ": h = " + std::to_string(g.h) + " and w = " + std::to_string(g.w) +
                       " must be multiples of the spatial merge size " + std::to_string(merge));
    }
    flat.insert(flat.end(), {g.t, g.h, g.w});
  }
  return flat;
}

VisionTower build_vision_tower(GraphBuilder& b, const VisionConfig& c, std::span<const ImageGrid> grids, ValueId pixel_values) {
  const std::vector<int64_t> flat = grid_attribute(grids, c.spatial_merge_size);
  const Attributes grid_attrs = {{"grids", flat}, {"merge", c.spatial_merge_size}};
  std::vector<int64_t> frames;
  for (const ImageGrid& g : grids) frames.insert(frames.end(), static_cast<size_t>(g.t), g.h * g.w);

  ValueId x = b.linear(pixel_values, b.weight(kPrefix + "patch_embed.proj.weight"), b.weight(kPrefix + "patch_embed.proj.bias"), "vision.patch_embed");
  const ValueId pos = b.op(OpKind::kVisionPosEmbed, {b.weight(kPrefix + "pos_embed.weight")}, grid_attrs, "vision.pos_embed");
  x = b.add(x, pos, "vision.embed");
  VisionTower tower;
  const auto& levels = c.deepstack_visual_indexes;
  for (int64_t i = 0; i < c.depth; ++i) {
    x = vision_block(b, c, grid_attrs, frames, x, i);
    for (size_t j = 0; j < levels.size(); ++j) {
      if (levels[j] != i) continue;
      const std::string label = "vision.deepstack." + std::to_string(j);
      tower.deepstack.push_back(patch_merger(b, c, x, kPrefix + "deepstack_merger_list." + std::to_string(j) + ".", true, label));
      b.mark(tower.deepstack.back(), label);
    }
  }
  tower.image_embeds = patch_merger(b, c, x, kPrefix + "merger.", false, "vision.merger");
  b.mark(tower.image_embeds, "vision.merger");
  return tower;
}

}  // namespace loopvla
