// Preprocessing two 224x224 camera frames for Qwen3-VL (smart_resize to 256x256, antialiased
// bicubic, normalize, patchify: 2 x 256 rows of 1536 floats), the control-step cost a two-view
// policy pays per observation. Medians over repeats, in the same run:
//   preprocess   runtime/preprocess's preprocess_images, the whole thing (what `loopvla preprocess` runs)
//   prepared     FramePreprocessor::run on both frames, filters and buffers prepared beforehand (the
//                generated runtime's per-step path: no allocation)
//   resize       the resize alone (resize_bicubic_antialias, both frames)
//   opencv       cv::resize INTER_CUBIC on the same frames (a different filter: for scale only)
// Only the ratios count (a shared machine: DESIGN.md section 7).
//   bench_preprocess [REPEATS]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "runtime/preprocess/bicubic_antialias.h"
#include "runtime/preprocess/image_preprocess.h"

namespace {

using namespace loopvla;

RgbImage frame(uint32_t seed) {
  RgbImage image{224, 224, std::vector<uint8_t>(224 * 224 * 3)};
  uint32_t state = seed;
  for (size_t k = 0; k < image.pixels.size(); ++k) {
    state = state * 1664525u + 1013904223u;
    image.pixels[k] = static_cast<uint8_t>((k / 3 % 224 + (k / 672) / 2 + (state >> 29)) & 0xff);
  }
  return image;
}

template <typename F>
double median_ms(int repeats, F&& body) {
  std::vector<double> times;
  for (int r = 0; r < repeats; ++r) {
    const auto start = std::chrono::steady_clock::now();
    body();
    times.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int repeats = argc > 1 ? std::max(1, std::atoi(argv[1])) : 51;
  PreprocessorConfig config;  // Qwen3-VL-2B's preprocessor_config.json
  config.min_pixels = 65536;
  config.max_pixels = 16777216;
  config.patch_size = 16;
  config.image_mean = config.image_std = {0.5f, 0.5f, 0.5f};
  const std::vector<RgbImage> frames = {frame(1), frame(2)};
  volatile float sink = 0;
  const double whole = median_ms(repeats, [&] { sink = preprocess_images(config, frames).pixel_values[7]; });
  std::vector<FramePreprocessor> prepared(2, FramePreprocessor(config, 224, 224));
  std::vector<float> pixel_values(static_cast<size_t>(2 * prepared[0].rows() * prepared[0].row_size()));
  const double step = median_ms(repeats, [&] {
    for (size_t i = 0; i < 2; ++i) {
      prepared[i].run(frames[i].pixels.data(), pixel_values.data() + i * pixel_values.size() / 2);
    }
    sink = pixel_values[9];
  });
  const double resize = median_ms(repeats, [&] {
    for (const RgbImage& f : frames) sink = resize_bicubic_antialias(f, 256, 256).pixels[5];
  });
  const double opencv = median_ms(repeats, [&] {
    for (const RgbImage& f : frames) {
      cv::Mat source(224, 224, CV_8UC3, const_cast<uint8_t*>(f.pixels.data())), target;
      cv::resize(source, target, cv::Size(256, 256), 0, 0, cv::INTER_CUBIC);
      sink = target.data[5];
    }
  });
  std::printf("two 224x224 frames -> pixel_values [512, 1536], median of %d:\n", repeats);
  std::printf("  preprocess  %8.3f ms\n", whole);
  std::printf("  prepared    %8.3f ms  (%.2f of preprocess)\n", step, step / whole);
  std::printf("  resize      %8.3f ms  (%.2f of prepared)\n", resize, resize / step);
  std::printf("  opencv      %8.3f ms  (INTER_CUBIC, for scale: resize / opencv = %.2f)\n", opencv, resize / opencv);
  return 0;
}
