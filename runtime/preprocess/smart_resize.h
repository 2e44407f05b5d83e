// Qwen2-VL's `smart_resize` (transformers, image_processing_qwen2_vl.py): the size an image is
// resized to before patchifying. Both sides become multiples of `factor` (patch_size * merge_size)
// and the area is brought into [min_pixels, max_pixels], keeping the aspect ratio roughly.
#pragma once

#include <cstdint>

namespace loopvla {

struct ImageSize {
  int64_t height = 0;
  int64_t width = 0;
  bool operator==(const ImageSize&) const = default;
};

// Computes in double exactly as the Python does: each side rounded to the factor with ties to
// even (Python's round); above max_pixels both sides shrink by sqrt(area / max_pixels) and floor
// (at least one factor); below min_pixels they grow by sqrt(min_pixels / area) and ceil.
// Throws InputError for a zero side or an aspect ratio above 200 (transformers' limit).
ImageSize smart_resize(int64_t height, int64_t width, int64_t factor, int64_t min_pixels, int64_t max_pixels);

}  // namespace loopvla
