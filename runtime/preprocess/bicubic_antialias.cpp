#include "runtime/preprocess/bicubic_antialias.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace loopvla {

namespace {

constexpr double kCubicA = -0.5;  // Keys; ATen uses it whenever antialias is on (Pillow's choice)
constexpr double kInterpSize = 4;  // bicubic reads 4 taps at scale 1

// ATen's aa_filter for bicubic: cubic_convolution1 / cubic_convolution2 of UpSample.h.
double keys_cubic(double x) {
  x = std::abs(x);
  if (x < 1.0) return ((kCubicA + 2) * x - (kCubicA + 3)) * x * x + 1;
  if (x < 2.0) return ((kCubicA * x - 5 * kCubicA) * x + 8 * kCubicA) * x - 4 * kCubicA;
  return 0.0;
}

// Float weights of one output pixel (HelperInterpBase::_compute_indices_min_size_weights_aa);
// returns their largest value after normalization.
double pixel_weights(int64_t i, int64_t input_size, double scale, double support, int64_t taps, double* w,
                     int64_t& first, int64_t& count) {
  const double center = scale * (static_cast<double>(i) + 0.5);
  const double invscale = scale >= 1.0 ? 1.0 / scale : 1.0;
  // Truncation toward zero, as the C++ cast in ATen.
  first = std::max(static_cast<int64_t>(center - support + 0.5), int64_t{0});
  count = std::min(static_cast<int64_t>(center + support + 0.5), input_size) - first;
  count = std::clamp(count, int64_t{0}, taps);
  double total = 0.0;
  for (int64_t j = 0; j < count; ++j) {
    w[j] = keys_cubic((static_cast<double>(j + first) - center + 0.5) * invscale);
    total += w[j];
  }
  double largest = 0.0;
  if (total != 0.0) {
    for (int64_t j = 0; j < count; ++j) {
      w[j] /= total;
      largest = std::max(largest, w[j]);
    }
  }
  for (int64_t j = count; j < taps; ++j) w[j] = 0.0;
  return largest;
}

// The largest precision p <= 22 at which round(largest * 2^p) stays below 2^15 (int16).
int weight_precision(double largest) {
  int p = 0;
  for (; p < 22; ++p) {
    const int next = static_cast<int>(0.5 + largest * static_cast<double>(1 << (p + 1)));
    if (next >= (1 << 15)) break;
  }
  return p;
}

int16_t to_fixed(double w, int precision) {
  const double v = w * static_cast<double>(1 << precision);
  return static_cast<int16_t>(v < 0 ? static_cast<int>(-0.5 + v) : static_cast<int>(0.5 + v));
}

uint8_t to_level(int32_t acc, int precision) { return static_cast<uint8_t>(std::clamp(acc >> precision, 0, 255)); }

}  // namespace

AxisFilter bicubic_antialias_filter(int64_t input_size, int64_t output_size) {
  if (input_size <= 0 || output_size <= 0) throw std::logic_error("bicubic_antialias_filter: empty axis");
  // area_pixel_compute_scale without align_corners and without an explicit scale factor.
  const double scale = static_cast<double>(input_size) / static_cast<double>(output_size);
  const double support = scale >= 1.0 ? (kInterpSize * 0.5) * scale : kInterpSize * 0.5;
  AxisFilter f;
  f.taps = static_cast<int64_t>(std::ceil(support)) * 2 + 1;
  f.first.resize(static_cast<size_t>(output_size));
  f.count.resize(static_cast<size_t>(output_size));
  std::vector<double> weights(static_cast<size_t>(output_size * f.taps));
  double largest = 0.0;
  for (int64_t i = 0; i < output_size; ++i) {
    largest = std::max(largest, pixel_weights(i, input_size, scale, support, f.taps, &weights[static_cast<size_t>(i * f.taps)],
                                              f.first[static_cast<size_t>(i)], f.count[static_cast<size_t>(i)]));
  }
  f.precision = weight_precision(largest);
  f.weights.resize(weights.size());
  for (size_t k = 0; k < weights.size(); ++k) f.weights[k] = to_fixed(weights[k], f.precision);
  return f;
}

// Each accumulator starts at half a unit (1 << (precision - 1)): the shift then rounds.
void resample_rows(const AxisFilter& filter, const uint8_t* in, int64_t height, int64_t width, uint8_t* out, int64_t out_width) {
  const int32_t half = 1 << (filter.precision - 1);
  for (int64_t y = 0; y < height; ++y) {
    const uint8_t* row = in + y * width * 3;
    uint8_t* dst = out + y * out_width * 3;
    for (int64_t x = 0; x < out_width; ++x) {
      const int16_t* w = filter.weights.data() + x * filter.taps;
      const uint8_t* s = row + filter.first[static_cast<size_t>(x)] * 3;
      int32_t r = half, g = half, b = half;
      for (int64_t j = 0, n = filter.count[static_cast<size_t>(x)]; j < n; ++j) {
        r += s[j * 3] * w[j];
        g += s[j * 3 + 1] * w[j];
        b += s[j * 3 + 2] * w[j];
      }
      dst[x * 3] = to_level(r, filter.precision);
      dst[x * 3 + 1] = to_level(g, filter.precision);
      dst[x * 3 + 2] = to_level(b, filter.precision);
    }
  }
}

// Rows are accumulated a chunk at a time in int32 on the stack (vectorizable, no allocation);
// integer sums do not depend on the order, so this is the same arithmetic as ATen's.
void resample_columns(const AxisFilter& filter, const uint8_t* in, int64_t /*height*/, int64_t width, uint8_t* out,
                      int64_t out_height) {
  constexpr int64_t kChunk = 512;
  const int64_t row_bytes = width * 3;
  const int32_t half = 1 << (filter.precision - 1);
  int32_t acc[kChunk];
  for (int64_t y = 0; y < out_height; ++y) {
    const int16_t* w = filter.weights.data() + y * filter.taps;
    const uint8_t* first_row = in + filter.first[static_cast<size_t>(y)] * row_bytes;
    const int64_t count = filter.count[static_cast<size_t>(y)];
    for (int64_t k0 = 0; k0 < row_bytes; k0 += kChunk) {
      const int64_t n = std::min(kChunk, row_bytes - k0);
      for (int64_t k = 0; k < n; ++k) acc[k] = half;
      for (int64_t j = 0; j < count; ++j) {
        const uint8_t* s = first_row + j * row_bytes + k0;
        const int32_t weight = w[j];
        for (int64_t k = 0; k < n; ++k) acc[k] += s[k] * weight;
      }
      uint8_t* dst = out + y * row_bytes + k0;
      for (int64_t k = 0; k < n; ++k) dst[k] = to_level(acc[k], filter.precision);
    }
  }
}

RgbImage resize_bicubic_antialias(const RgbImage& image, int64_t out_height, int64_t out_width) {
  if (out_height <= 0 || out_width <= 0) throw std::logic_error("resize_bicubic_antialias: empty output");
  RgbImage result = image;
  if (out_width != image.width) {
    RgbImage wide{image.height, out_width, std::vector<uint8_t>(static_cast<size_t>(image.height * out_width * 3))};
    resample_rows(bicubic_antialias_filter(image.width, out_width), result.pixels.data(), image.height, image.width,
                  wide.pixels.data(), out_width);
    result = std::move(wide);
  }
  if (out_height != image.height) {
    RgbImage tall{out_height, result.width, std::vector<uint8_t>(static_cast<size_t>(out_height * result.width * 3))};
    resample_columns(bicubic_antialias_filter(image.height, out_height), result.pixels.data(), image.height, result.width,
                     tall.pixels.data(), out_height);
    result = std::move(tall);
  }
  return result;
}

}  // namespace loopvla
