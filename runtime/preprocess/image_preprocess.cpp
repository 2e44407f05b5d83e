#include "runtime/preprocess/image_preprocess.h"

#include <cmath>
#include <string>

#include "runtime/error.h"

namespace loopvla {

namespace {

std::string size_text(int64_t height, int64_t width) { return std::to_string(width) + "x" + std::to_string(height); }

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

// Writes one image's rows. transformers views the frames [T, C, H, W] as
// [gt, T, C, gh/m, m, P, gw/m, m, P] and permutes to (gt, gh/m, gw/m, m, m, C, T, P, P):
// rows run over 2x2 merge blocks (row-major), then the patches inside a block; each row holds
// channel, frame, patch row, patch column. All T frames are the same picture here.
void write_patches(const PreprocessorConfig& config, const std::array<std::array<float, 256>, 3>& level_values,
                   const uint8_t* hwc, ImageSize size, float* out) {
  const int64_t p = config.patch_size, m = config.merge_size, t_frames = config.temporal_patch_size;
  const int64_t blocks_h = size.height / (p * m), blocks_w = size.width / (p * m);
  for (int64_t bh = 0; bh < blocks_h; ++bh) {
    for (int64_t bw = 0; bw < blocks_w; ++bw) {
      for (int64_t mh = 0; mh < m; ++mh) {
        for (int64_t mw = 0; mw < m; ++mw) {
          const int64_t y0 = (bh * m + mh) * p, x0 = (bw * m + mw) * p;
          for (size_t c = 0; c < 3; ++c) {
            for (int64_t t = 0; t < t_frames; ++t) {
              for (int64_t py = 0; py < p; ++py) {
                const uint8_t* row = hwc + ((y0 + py) * size.width + x0) * 3 + c;
                const float* values = level_values[c].data();
                for (int64_t px = 0; px < p; ++px) *out++ = values[row[px * 3]];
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

FramePreprocessor::FramePreprocessor(const PreprocessorConfig& config, int64_t height, int64_t width)
    : config_(config), input_{height, width} {
  validate_preprocessor_config(config);
  const ChannelAffine affine = channel_affine(config);
  for (size_t c = 0; c < 3; ++c) {
    for (int level = 0; level < 256; ++level) level_values_[c][static_cast<size_t>(level)] = transform(affine, static_cast<uint8_t>(level), c);
  }
  output_ = preprocessed_size(config, height, width);
  // The resize runs only when the size changes (torchvision returns the image untouched).
  if (output_.width != width) {
    along_rows_ = bicubic_antialias_filter(width, output_.width);
    widened_.resize(static_cast<size_t>(height * output_.width * 3));
  }
  if (output_.height != height) {
    along_columns_ = bicubic_antialias_filter(height, output_.height);
    resized_.resize(static_cast<size_t>(output_.height * output_.width * 3));
  }
}

std::array<int64_t, 3> FramePreprocessor::grid_thw() const {
  return {1, output_.height / config_.patch_size, output_.width / config_.patch_size};
}

int64_t FramePreprocessor::rows() const { return output_.height * output_.width / (config_.patch_size * config_.patch_size); }

int64_t FramePreprocessor::row_size() const { return 3 * config_.temporal_patch_size * config_.patch_size * config_.patch_size; }

void FramePreprocessor::run(const uint8_t* hwc, float* pixel_values) {
  const uint8_t* image = hwc;
  if (!widened_.empty()) {
    resample_rows(along_rows_, image, input_.height, input_.width, widened_.data(), output_.width);
    image = widened_.data();
  }
  if (!resized_.empty()) {
    resample_columns(along_columns_, image, input_.height, output_.width, resized_.data(), output_.height);
    image = resized_.data();
  }
  write_patches(config_, level_values_, image, output_, pixel_values);
}

PreprocessedImages preprocess_images(const PreprocessorConfig& config, const std::vector<RgbImage>& images) {
  validate_preprocessor_config(config);
  std::vector<FramePreprocessor> frames;
  PreprocessedImages result;
  result.row_size = 3 * config.temporal_patch_size * config.patch_size * config.patch_size;
  int64_t rows = 0;
  for (size_t i = 0; i < images.size(); ++i) {
    const RgbImage& image = images[i];
    if (image.height <= 0 || image.width <= 0 ||
        image.pixels.size() != static_cast<size_t>(image.height * image.width * RgbImage::kChannels)) {
      throw InputError("image " + std::to_string(i) + " is empty or its pixel buffer does not match " +
                       size_text(image.height, image.width));
    }
    frames.emplace_back(config, image.height, image.width);
    rows += frames.back().rows();
  }
  result.pixel_values.resize(static_cast<size_t>(rows * result.row_size));
  float* out = result.pixel_values.data();
  for (size_t i = 0; i < images.size(); ++i) {
    frames[i].run(images[i].pixels.data(), out);
    out += frames[i].rows() * result.row_size;
    const auto grid = frames[i].grid_thw();
    result.grid_thw.insert(result.grid_thw.end(), grid.begin(), grid.end());
  }
  return result;
}

}  // namespace loopvla
