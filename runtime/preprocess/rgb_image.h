// An 8-bit RGB picture as cameras and image files deliver it: rows top to bottom, pixels left to
// right, channels R, G, B interleaved (HWC). The preprocessing input; no OpenCV type crosses here.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace loopvla {

struct RgbImage {
  int64_t height = 0;
  int64_t width = 0;
  std::vector<uint8_t> pixels;  // [height, width, 3]

  static constexpr int64_t kChannels = 3;
  uint8_t at(int64_t y, int64_t x, int64_t c) const { return pixels[static_cast<size_t>((y * width + x) * kChannels + c)]; }
};

}  // namespace loopvla
