// The resize of transformers' fast Qwen2-VL image processor: torchvision's resize of a uint8
// image with bicubic interpolation and antialias, which on CPU runs ATen's native uint8 kernel
// (`_upsample_bicubic2d_aa`, UpSampleKernel.cpp). Reproduced to the bit:
//  - per axis, Keys' cubic (a = -0.5) with its support widened by the downscale factor, weights
//    computed in double, normalized per output pixel, then converted to int16 fixed point with
//    the largest precision (<= 22 bits) that keeps the largest weight of the axis below 2^15;
//  - horizontal pass first, then vertical, each accumulating in int32 with a half-unit bias,
//    shifting and clamping to [0, 255] (so the intermediate image is uint8, as in ATen).
// OpenCV's INTER_CUBIC (a = -0.75, no antialias) is a different filter: see the README numbers.
#pragma once

#include <cstdint>
#include <vector>

#include "runtime/preprocess/rgb_image.h"

namespace loopvla {

// One axis' resampling filter: output pixel i reads `count[i]` inputs from `first[i]` with the
// int16 weights at weights[i * taps ...]; results are shifted right by `precision` bits.
struct AxisFilter {
  int64_t taps = 0;
  std::vector<int64_t> first;
  std::vector<int64_t> count;
  std::vector<int16_t> weights;
  int precision = 0;
};

AxisFilter bicubic_antialias_filter(int64_t input_size, int64_t output_size);

// One pass over interleaved RGB rows, into caller-owned memory (no allocation): along each row
// (`filter` maps width -> out width) or along each column (height -> out height).
void resample_rows(const AxisFilter& filter, const uint8_t* in, int64_t height, int64_t width, uint8_t* out, int64_t out_width);
void resample_columns(const AxisFilter& filter, const uint8_t* in, int64_t height, int64_t width, uint8_t* out,
                      int64_t out_height);

// Resizes to out_height x out_width (both positive). Same size: a copy, as in ATen.
RgbImage resize_bicubic_antialias(const RgbImage& image, int64_t out_height, int64_t out_width);

}  // namespace loopvla
