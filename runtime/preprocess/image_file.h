// Reads a PNG or JPEG file into an RgbImage, as transformers sees it after PIL's
// `convert_to_rgb`: grey and palette images become RGB, and transparency is composited onto a
// white background with PIL's integer alpha_composite. Decoding uses libpng and libjpeg-turbo
// directly (the decoders OpenCV's imgcodecs wraps): linking imgcodecs would load GDAL and about
// 130 more shared libraries into every loopvla command.
//
// The runtime's copy, so that a generated project's `policy --image` decodes exactly as
// `loopvla run --image` does: same source as pipeline/image_file.{h,cpp}, which can become a use
// of this one. Compiled only where libpng and libjpeg are found (generated projects: optional).
#pragma once

#include <string>

#include "runtime/preprocess/rgb_image.h"

namespace loopvla {

// Throws InputError naming the file for a missing, empty, truncated or corrupt file and for
// anything that is not a PNG or JPEG image.
RgbImage read_image_file(const std::string& path);

// The same from bytes already in memory; `name` is used in error messages.
RgbImage decode_image(const std::string& bytes, const std::string& name);

}  // namespace loopvla
