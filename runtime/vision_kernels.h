// Kernels of the Qwen3-VL vision tower that the decoder does not have: the learned position grid
// resampled to each image, the 2-D rotary embedding, and attention confined to each frame.
//
// Patches are in merge-block order, as Qwen2-VL's image processor writes pixel_values: for each
// image, each frame t, each merge block (block row, block column), each patch (row, column) inside
// the block. `grids` holds (t, h, w) per image in patches; h and w are multiples of `merge`.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "runtime/exec_context.h"
#include "runtime/kernels.h"

namespace loopvla::kernels {

struct PatchCoord {
  int64_t row, col;  // in the image's patch grid
};

// Every patch's (row, col), images and frames in order, in merge-block order.
std::vector<PatchCoord> vision_patch_coords(std::span<const int64_t> grids, int64_t merge);

// The rows of each frame (h * w, repeated t times per image): the attention segments.
std::vector<int64_t> vision_frame_lengths(std::span<const int64_t> grids);

// out[patches, dim]: table [side*side, dim] sampled bilinearly with aligned corners at
// linspace(0, side-1, h) x linspace(0, side-1, w) for each image, the four corners summed in the
// order (floor, floor), (floor, ceil), (ceil, floor), (ceil, ceil) as transformers does.
void vision_pos_embed(const float* table, int64_t side, int64_t dim, std::span<const int64_t> grids, int64_t merge, float* out);

// Rotate-half RoPE over x[patches, heads, head_dim]: pair i < head_dim/4 turns by row * f_i, pair
// head_dim/4 + i by col * f_i, f_i = theta^(-4i/head_dim) (angles in f32 as transformers). In two
// halves, since the tables depend on the grids alone (folded into constants by codegen, computed
// once by the interpreter): cos and sin [patches, head_dim/2] of every patch's angles, then the
// rotation that reads them.
void vision_rope_tables(int64_t head_dim, std::span<const int64_t> grids, int64_t merge, double theta, float* cos, float* sin);
void vision_rope_apply(const float* x, int64_t patches, int64_t heads, int64_t head_dim, const float* cos, const float* sin, float* out);

// Bidirectional attention within consecutive runs of `segments` rows of q, k, v [R, heads, dim]
// (the decoder's attention kernel with no mask, once per segment). Scratch: the context's, sized
// by attention_context_scratch_floats(longest segment, dim, threads).
void segment_attention(Mode mode, const float* q, const float* k, const float* v, int64_t heads, int64_t dim, float scale,
                       std::span<const int64_t> segments, float* out, const ExecContext& context);

}  // namespace loopvla::kernels
