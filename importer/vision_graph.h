// Qwen3-VL's vision tower as graph ops, specialized to the images' grids (known before the graph is
// built: `run` reads them from image_grid_thw, `convert` from --image-grid, a deployed policy has a
// fixed camera resolution):
//   x = patch_embed(pixel_values) + vision_pos_embed(pos_embed)      [patches, D]
//   per block: x += proj(segment_attention(vision_rope(q), vision_rope(k), v)) of qkv(layer_norm(x))
//              x += fc2(act(fc1(layer_norm(x))))
//   after the blocks in deepstack_visual_indexes: deepstack_j = merger_j(x)   (norm after the 2x2 shuffle)
//   image_embeds = merger(x)                                                   (norm before the shuffle)
// Weights keep their checkpoint names (model.visual.*); the Conv3d patch weight is registered as
// the [D, C*T*P*P] matrix it is over one pixel_values row (same bytes).
#pragma once

#include <span>
#include <string>
#include <vector>

#include "graph/builder.h"
#include "importer/checkpoint.h"
#include "importer/tensor_table.h"
#include "runtime/positions.h"

namespace loopvla {

// Every tensor of the tower under model.visual., with the shapes the vision config implies.
std::vector<TensorSpec> vision_tensor_table(const VisionConfig& config);

// Checks the checkpoint's model.visual.* tensors against the table (missing, mis-shaped, not
// float: InputError naming the tensor) and registers them in the graph's weight table.
void add_vision_weights(Graph& graph, const DecoderCheckpoint& checkpoint);

// The grids as the ops' `grids` attribute: (t, h, w) per image. InputError when a side is not a
// multiple of the merge size or a count is not positive.
std::vector<int64_t> grid_attribute(std::span<const ImageGrid> grids, int64_t merge);

struct VisionTower {
  ValueId image_embeds = kNoValue;     // [tokens, out_hidden], tokens = patches / merge^2
  std::vector<ValueId> deepstack;      // one [tokens, out_hidden] per DeepStack level
};

// The tower on `pixel_values` f32[patches, C*T*P*P]; nodes named "vision.*", each block's output
// marked "vision.blocks.N" for `--mark all`.
VisionTower build_vision_tower(GraphBuilder& b, const VisionConfig& config, std::span<const ImageGrid> grids, ValueId pixel_values);

}  // namespace loopvla
