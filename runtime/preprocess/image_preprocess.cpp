#include "runtime/preprocess/image_preprocess.h"

#include <cmath>
#include <string>

#include "runtime/error.h"
#include "runtime/preprocess/bicubic_antialias.h"

namespace loopvla {

namespace {

std::string size_text(int64_t height, int64_t width) { return std::to_string(width) + "x" + std::to_string(height); }

// Per channel, what the processor computes from a pixel value x (a float32 of a uint8).
// transformers fuses rescale into normalize: mean and std become float32 tensors multiplied by
// 1/rescale_factor, then (x - mean') / std' in float32 (torchvision's normalize).
struct ChannelAffine {
  std::array<float, 3> mean{0.f, 0.f, 0.f};
  std::array<float, 3> std{1.f, 1.f, 1.f};
  float scale = 1.f;  // rescale without normalize: x * float32(rescale_factor)
  bool divide = false;
};

ChannelAffine channel_affine(const PreprocessorConfig& config) {
  ChannelAffine a;
  if (config.do_normalize) {
    a.divide = true;
    const float inverse = config.do_rescale ? static_cast<float>(1.0 / config.rescale_factor) : 1.f;
    for (size_t c = 0; c < 3; ++c) {
      a.mean[c] = config.do_rescale ? config.image_mean[c] * inverse : config.image_mean[c];
      a.std[c] = config.do_rescale ? config.image_std[c] * inverse : config.image_std[c];
    }
  } else if (config.do_rescale) {
    a.scale = static_cast<float>(config.rescale_factor);
  }
  return a;
}

float transform(const ChannelAffine& a, uint8_t value, size_t c) {
  const float x = static_cast<float>(value);
  return a.divide ? (x - a.mean[c]) / a.std[c] : x * a.scale;
}

// Appends one image's rows. transformers views the frames [T, C, H, W] as
// [gt, T, C, gh/m, m, P, gw/m, m, P] and permutes to (gt, gh/m, gw/m, m, m, C, T, P, P):
// rows run over 2x2 merge blocks (row-major), then the patches inside a block; each row holds
// channel, frame, patch row, patch column. All T frames are the same picture here.
void append_patches(const PreprocessorConfig& config, const ChannelAffine& affine, const RgbImage& image,
                    std::vector<float>& out) {
  const int64_t p = config.patch_size, m = config.merge_size, t_frames = config.temporal_patch_size;
  const int64_t blocks_h = image.height / (p * m), blocks_w = image.width / (p * m);
  for (int64_t bh = 0; bh < blocks_h; ++bh) {
    for (int64_t bw = 0; bw < blocks_w; ++bw) {
      for (int64_t mh = 0; mh < m; ++mh) {
        for (int64_t mw = 0; mw < m; ++mw) {
          const int64_t y0 = (bh * m + mh) * p, x0 = (bw * m + mw) * p;
          for (size_t c = 0; c < 3; ++c) {
            for (int64_t t = 0; t < t_frames; ++t) {
              for (int64_t py = 0; py < p; ++py) {
                for (int64_t px = 0; px < p; ++px) {
                  out.push_back(transform(affine, image.at(y0 + py, x0 + px, static_cast<int64_t>(c)), c));
                }
              }
            }
          }
        }
      }
    }
  }
}

}  // namespace

void validate_preprocessor_config(const PreprocessorConfig& config) {
  auto positive = [](int64_t value, const char* name) {
    if (value <= 0) throw InputError(std::string(name) + " must be positive, got " + std::to_string(value));
  };
  positive(config.patch_size, "patch_size");
  positive(config.merge_size, "merge_size");
  positive(config.temporal_patch_size, "temporal_patch_size");
  positive(config.min_pixels, "min_pixels (size.shortest_edge)");
  positive(config.max_pixels, "max_pixels (size.longest_edge)");
  if (config.min_pixels > config.max_pixels) {
    throw InputError("min_pixels " + std::to_string(config.min_pixels) + " exceeds max_pixels " +
                     std::to_string(config.max_pixels));
  }
  if (config.patch_size > 1024 || config.merge_size > 64 || config.temporal_patch_size > 64) {
    throw InputError("patch_size / merge_size / temporal_patch_size out of range (" + std::to_string(config.patch_size) +
                     ", " + std::to_string(config.merge_size) + ", " + std::to_string(config.temporal_patch_size) + ")");
  }
  for (size_t c = 0; c < 3; ++c) {
    if (!std::isfinite(config.image_mean[c])) throw InputError("image_mean[" + std::to_string(c) + "] is not finite");
    if (!std::isfinite(config.image_std[c]) || config.image_std[c] <= 0.f) {
      throw InputError("image_std[" + std::to_string(c) + "] must be positive and finite");
    }
  }
  if (!std::isfinite(config.rescale_factor) || config.rescale_factor <= 0.0) {
    throw InputError("rescale_factor must be positive and finite");
  }
}

ImageSize preprocessed_size(const PreprocessorConfig& config, int64_t height, int64_t width) {
  const int64_t factor = config.patch_size * config.merge_size;
  if (config.do_resize) return smart_resize(height, width, factor, config.min_pixels, config.max_pixels);
  if (height <= 0 || width <= 0 || height % factor != 0 || width % factor != 0) {
    throw InputError("image is " + size_text(height, width) + " and do_resize is false: both sides must be multiples of " +
                     "patch_size * merge_size = " + std::to_string(factor));
  }
  return {height, width};
}

PreprocessedImages preprocess_images(const PreprocessorConfig& config, const std::vector<RgbImage>& images) {
  validate_preprocessor_config(config);
  const ChannelAffine affine = channel_affine(config);
  PreprocessedImages result;
  result.row_size = 3 * config.temporal_patch_size * config.patch_size * config.patch_size;
  for (size_t i = 0; i < images.size(); ++i) {
    const RgbImage& image = images[i];
    if (image.height <= 0 || image.width <= 0 ||
        image.pixels.size() != static_cast<size_t>(image.height * image.width * RgbImage::kChannels)) {
      throw InputError("image " + std::to_string(i) + " is empty or its pixel buffer does not match " +
                       size_text(image.height, image.width));
    }
    const ImageSize size = preprocessed_size(config, image.height, image.width);
    // The resize runs only when the size changes (torchvision returns the image untouched).
    const bool same = size.height == image.height && size.width == image.width;
    const RgbImage resized = same ? RgbImage{} : resize_bicubic_antialias(image, size.height, size.width);
    append_patches(config, affine, same ? image : resized, result.pixel_values);
    result.grid_thw.insert(result.grid_thw.end(), {1, size.height / config.patch_size, size.width / config.patch_size});
  }
  return result;
}

}  // namespace loopvla
