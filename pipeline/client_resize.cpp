#include "pipeline/client_resize.h"

#include <charconv>

#include <opencv2/imgproc.hpp>

#include "runtime/error.h"

namespace loopvla {

ClientInterpolation parse_client_interpolation(const std::string& name) {
  if (name == "area") return ClientInterpolation::kArea;
  if (name == "bicubic") return ClientInterpolation::kBicubic;
  throw InputError("--interpolation must be area or bicubic, got '" + name + "'");
}

void parse_resize_spec(const std::string& spec, int64_t& width, int64_t& height, const std::string& flag) {
  const size_t x = spec.find('x');
  auto number = [&](size_t begin, size_t end, int64_t& value) {
    const char* first = spec.data() + begin;
    const char* last = spec.data() + end;
    const auto [ptr, ec] = std::from_chars(first, last, value);
    return begin < end && ec == std::errc() && ptr == last && value >= 1 && value <= 16384;
  };
  if (x == std::string::npos || !number(0, x, width) || !number(x + 1, spec.size(), height)) {
    throw InputError(flag + " must be WIDTHxHEIGHT with sides in 1..16384 (e.g. 224x224), got '" + spec + "'");
  }
}

RgbImage client_resize(const RgbImage& image, int64_t width, int64_t height, ClientInterpolation interpolation) {
  // OpenCV reads the interleaved bytes in place; channel order does not matter to a resize.
  const cv::Mat source(static_cast<int>(image.height), static_cast<int>(image.width), CV_8UC3,
                       const_cast<uint8_t*>(image.pixels.data()));
  RgbImage out{height, width, std::vector<uint8_t>(static_cast<size_t>(width * height * 3))};
  cv::Mat target(static_cast<int>(height), static_cast<int>(width), CV_8UC3, out.pixels.data());
  const int flag = interpolation == ClientInterpolation::kArea ? cv::INTER_AREA : cv::INTER_CUBIC;
  cv::resize(source, target, target.size(), 0, 0, flag);
  return out;
}

}  // namespace loopvla
