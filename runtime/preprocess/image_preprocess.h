// Camera frames to the vision tower's input, exactly as transformers' Qwen2VLImageProcessorFast
// computes it (the processor of Qwen2-VL, Qwen2.5-VL and Qwen3-VL):
//   RGB uint8 -> smart_resize -> antialiased bicubic resize (only when the size changes)
//   -> rescale (x / 255) and normalize ((x - mean) / std, fused as transformers fuses them)
//   -> channels first, the single frame repeated to temporal_patch_size frames
//   -> patches in merge-block order: pixel_values [t*h*w, C*T*P*P], image_grid_thw (t, h, w).
// No OpenCV and no JSON here: the generated runtime compiles this file with its parameters fixed.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "runtime/preprocess/rgb_image.h"
#include "runtime/preprocess/smart_resize.h"

namespace loopvla {

// The processor's parameters; the defaults are Qwen2VLImageProcessorFast's class defaults.
struct PreprocessorConfig {
  int64_t min_pixels = 56 * 56;         // size.shortest_edge
  int64_t max_pixels = 28 * 28 * 1280;  // size.longest_edge
  int64_t patch_size = 14;
  int64_t merge_size = 2;
  int64_t temporal_patch_size = 2;
  std::array<float, 3> image_mean{0.48145466f, 0.4578275f, 0.40821073f};  // OPENAI_CLIP_MEAN
  std::array<float, 3> image_std{0.26862954f, 0.26130258f, 0.27577711f};  // OPENAI_CLIP_STD
  double rescale_factor = 1.0 / 255.0;
  bool do_resize = true;
  bool do_rescale = true;
  bool do_normalize = true;
};

// Throws InputError naming the first field whose value is unusable.
void validate_preprocessor_config(const PreprocessorConfig& config);

// The size an image of this size is patchified at (smart_resize, or unchanged without do_resize).
ImageSize preprocessed_size(const PreprocessorConfig& config, int64_t height, int64_t width);

struct PreprocessedImages {
  int64_t row_size = 0;              // C * T * P * P
  std::vector<float> pixel_values;   // [rows, row_size], images in the order given
  std::vector<int64_t> grid_thw;     // [images, 3]
  int64_t rows() const { return row_size == 0 ? 0 : static_cast<int64_t>(pixel_values.size()) / row_size; }
};

// Throws InputError for an empty image or one whose size does not fit the config.
PreprocessedImages preprocess_images(const PreprocessorConfig& config, const std::vector<RgbImage>& images);

}  // namespace loopvla
