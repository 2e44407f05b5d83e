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

#include "runtime/preprocess/bicubic_antialias.h"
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

// Per channel, what the processor computes from a pixel value x (a float32 of a uint8).
// transformers fuses rescale into normalize: mean and std become float32 tensors multiplied by
// 1/rescale_factor, then (x - mean') / std' in float32 (torchvision's normalize).
struct ChannelAffine {
  std::array<float, 3> mean{0.f, 0.f, 0.f};
  std::array<float, 3> std{1.f, 1.f, 1.f};
  float scale = 1.f;  // rescale without normalize: x * float32(rescale_factor)
  bool divide = false;
};

// One camera's frames at a fixed input size: the target size, filters and buffers are prepared
// once, so run() allocates nothing (the generated runtime's per-step path).
class FramePreprocessor {
 public:
  // Throws InputError for a config or input size that cannot be preprocessed.
  FramePreprocessor(const PreprocessorConfig& config, int64_t height, int64_t width);

  ImageSize input_size() const { return input_; }
  ImageSize output_size() const { return output_; }
  std::array<int64_t, 3> grid_thw() const;
  int64_t rows() const;
  int64_t row_size() const;
  // `hwc`: input_size() RGB bytes; `pixel_values`: room for rows() * row_size() floats.
  void run(const uint8_t* hwc, float* pixel_values);

 private:
  PreprocessorConfig config_;
  // The value of every uint8 level per channel (ChannelAffine applied once): the same floats
  // as computing it per pixel, for a table lookup.
  std::array<std::array<float, 256>, 3> level_values_{};
  ImageSize input_, output_;
  AxisFilter along_rows_, along_columns_;  // used when the width / the height changes
  std::vector<uint8_t> widened_, resized_;
};

struct PreprocessedImages {
  int64_t row_size = 0;              // C * T * P * P
  std::vector<float> pixel_values;   // [rows, row_size], images in the order given
  std::vector<int64_t> grid_thw;     // [images, 3]
  int64_t rows() const { return row_size == 0 ? 0 : static_cast<int64_t>(pixel_values.size()) / row_size; }
};

// Throws InputError for an empty image or one whose size does not fit the config.
PreprocessedImages preprocess_images(const PreprocessorConfig& config, const std::vector<RgbImage>& images);

}  // namespace loopvla
