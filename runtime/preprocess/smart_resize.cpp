#include "runtime/preprocess/smart_resize.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "runtime/error.h"

namespace loopvla {

namespace {

// Python's round(a / b) for positive ints: true division (correctly rounded, as IEEE division of
// the exactly converted operands is), then ties to even (nearbyint in the default rounding mode).
int64_t round_half_even_div(int64_t a, int64_t b) {
  return static_cast<int64_t>(std::nearbyint(static_cast<double>(a) / static_cast<double>(b)));
}

}  // namespace

ImageSize smart_resize(int64_t height, int64_t width, int64_t factor, int64_t min_pixels, int64_t max_pixels) {
  if (height <= 0 || width <= 0) {
    throw InputError("image is " + std::to_string(width) + "x" + std::to_string(height) + ": both sides must be positive");
  }
  const double ratio = static_cast<double>(std::max(height, width)) / static_cast<double>(std::min(height, width));
  if (ratio > 200.0) {
    throw InputError("image is " + std::to_string(width) + "x" + std::to_string(height) +
                     ": the aspect ratio must be at most 200 (Qwen2-VL's smart_resize)");
  }
  const double h = static_cast<double>(height);
  const double w = static_cast<double>(width);
  const double f = static_cast<double>(factor);
  int64_t h_bar = round_half_even_div(height, factor) * factor;
  int64_t w_bar = round_half_even_div(width, factor) * factor;
  if (h_bar * w_bar > max_pixels) {
    const double beta = std::sqrt(static_cast<double>(height * width) / static_cast<double>(max_pixels));
    h_bar = std::max(factor, static_cast<int64_t>(std::floor(h / beta / f)) * factor);
    w_bar = std::max(factor, static_cast<int64_t>(std::floor(w / beta / f)) * factor);
  } else if (h_bar * w_bar < min_pixels) {
    const double beta = std::sqrt(static_cast<double>(min_pixels) / static_cast<double>(height * width));
    h_bar = static_cast<int64_t>(std::ceil(h * beta / f)) * factor;
    w_bar = static_cast<int64_t>(std::ceil(w * beta / f)) * factor;
  }
  return {h_bar, w_bar};
}

}  // namespace loopvla
