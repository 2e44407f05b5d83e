// The client-side resize a robot client applies before sending a frame (StarVLA's LIBERO client:
// cv2.resize to 224x224 with INTER_AREA). It is OpenCV's, not the processor's: the processor's
// own resize (runtime/preprocess/bicubic_antialias.h) runs afterwards, in preprocess_images.
#pragma once

#include <cstdint>
#include <string>

#include "runtime/preprocess/rgb_image.h"

namespace loopvla {

enum class ClientInterpolation { kArea, kBicubic };  // cv::INTER_AREA, cv::INTER_CUBIC

// "area" or "bicubic"; anything else is an InputError naming the flag value.
ClientInterpolation parse_client_interpolation(const std::string& name);

// "WxH" (e.g. 224x224) into width and height, both in [1, 16384]; InputError otherwise.
void parse_resize_spec(const std::string& spec, int64_t& width, int64_t& height, const std::string& flag = "--resize");

RgbImage client_resize(const RgbImage& image, int64_t width, int64_t height, ClientInterpolation interpolation);

}  // namespace loopvla
