// Position ids for rotary embeddings.
//
// Qwen3-VL (M-RoPE) gives every token three positions (t, h, w). Text tokens have t = h = w,
// counting up. An image's tokens sit on its merged patch grid: token (ti, hi, wi) of an image
// that starts after position p gets (p + ti, p + hi, p + wi); the text after the image continues
// from one past the largest position the image used. This matches transformers'
// Qwen3VLModel.get_rope_index for images.
#pragma once

#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "runtime/host_tensor.h"

namespace loopvla {

struct ImageGrid {
  int64_t t = 1, h = 0, w = 0;  // in patches, before the spatial merge (as image_grid_thw)
};

// 0, 1, ..., seq-1.
std::vector<int64_t> sequential_positions(int64_t seq);

// [3, seq] row-major (t row, h row, w row). Each run of `image_token_id` in `ids` is one image and
// takes the next grid; its length must be t * (h / merge) * (w / merge). Throws InputError when
// the placeholders and the grids disagree.
std::vector<int64_t> mrope_positions(std::span<const int64_t> ids, int64_t image_token_id, std::span<const ImageGrid> grids,
                                     int64_t spatial_merge);

// The rows of inputs["image_grid_thw"] (i64 [images, 3]); none when absent. InputError when it is
// malformed.
std::vector<ImageGrid> image_grids_of(const std::map<std::string, HostTensor>& inputs);

// position_ids for `inputs` (input_ids [S], and image_grid_thw [images, 3] when the prompt holds
// images) as a model whose position_ids input has `rank` takes them: 0..S-1 (rank 1) or M-RoPE
// ids [3, S] (rank 2). Shared by `loopvla run`/`verify` and the generated runtimes' program.
// Throws InputError for missing or malformed input_ids or grids.
HostTensor position_ids_for(const std::map<std::string, HostTensor>& inputs, int64_t rank, int64_t image_token_id, int64_t spatial_merge);

}  // namespace loopvla
