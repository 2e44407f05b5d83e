// Image preprocessing (runtime/preprocess, pipeline/preprocess, `loopvla preprocess`): smart_resize
// against values of transformers' Python function, the antialiased bicubic against hand-derived
// weights, the patch order against its inverse mapping, image files and bad input. The numbers
// against PyTorch are in tests/reference/check_preprocess.py (ctest Reference.PreprocessMatchesPyTorch).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <jpeglib.h>
#include <png.h>

#include <opencv2/imgproc.hpp>

#include "pipeline/client_resize.h"
#include "runtime/preprocess/image_file.h"
#include "pipeline/policy_prompt.h"
#include "pipeline/convert.h"
#include "pipeline/synth.h"
#include "importer/model_loader.h"
#include "runtime/tokenizer/qwen3_vl_prompt.h"
#include "pipeline/preprocess.h"
#include "runtime/error.h"
#include "runtime/io/tensor_io.h"
#include "runtime/preprocess/bicubic_antialias.h"
#include "runtime/preprocess/image_preprocess.h"
#include "runtime/preprocess/smart_resize.h"
#include "test_util.h"

namespace loopvla {
namespace {

using test::ScratchDir;

constexpr const char* kQwen3VlConfig = R"({
  "size": {"longest_edge": 16777216, "shortest_edge": 65536}, "patch_size": 16, "temporal_patch_size": 2,
  "merge_size": 2, "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5], "rescale_factor": 0.00392156862745098,
  "do_resize": true, "do_rescale": true, "do_normalize": true, "do_convert_rgb": true, "resample": 3,
  "processor_class": "Qwen3VLProcessor", "image_processor_type": "Qwen2VLImageProcessorFast"})";

// A camera-like picture: smooth shading, hard-edged boxes and seeded noise, kept inside [16, 239].
RgbImage camera_like(int64_t height, int64_t width, uint32_t seed) {
  RgbImage image{height, width, std::vector<uint8_t>(static_cast<size_t>(height * width * 3))};
  uint32_t state = seed;
  auto noise = [&] {
    state = state * 1664525u + 1013904223u;
    return static_cast<double>(state >> 24) / 32.0 - 4.0;  // [-4, 4)
  };
  for (int64_t y = 0; y < height; ++y) {
    for (int64_t x = 0; x < width; ++x) {
      for (int64_t c = 0; c < 3; ++c) {
        double v = 128 + 40 * std::sin(0.031 * static_cast<double>(y * (c + 1)) + 0.017 * static_cast<double>(x));
        if ((x / 37 + y / 29 + c) % 3 == 0) v += 60;
        if (((x - width / 2) * (x - width / 2) + (y - height / 3) * (y - height / 3)) < height * width / 30) v -= 70;
        v = std::clamp(std::round(v + noise()), 16.0, 239.0);
        image.pixels[static_cast<size_t>((y * width + x) * 3 + c)] = static_cast<uint8_t>(v);
      }
    }
  }
  return image;
}

std::string encode_png(const RgbImage& image, bool with_alpha = false, uint8_t alpha = 255) {
  png_image info;
  std::memset(&info, 0, sizeof info);
  info.version = PNG_IMAGE_VERSION;
  info.width = static_cast<uint32_t>(image.width);
  info.height = static_cast<uint32_t>(image.height);
  info.format = with_alpha ? PNG_FORMAT_RGBA : PNG_FORMAT_RGB;
  std::vector<uint8_t> source = image.pixels;
  if (with_alpha) {
    source.assign(image.pixels.size() / 3 * 4, alpha);
    for (size_t i = 0, n = image.pixels.size() / 3; i < n; ++i) {
      for (size_t c = 0; c < 3; ++c) source[i * 4 + c] = image.pixels[i * 3 + c];
    }
  }
  png_alloc_size_t size = 0;
  EXPECT_TRUE(png_image_write_to_memory(&info, nullptr, &size, 0, source.data(), 0, nullptr));
  std::string bytes(size, '\0');
  EXPECT_TRUE(png_image_write_to_memory(&info, bytes.data(), &size, 0, source.data(), 0, nullptr));
  bytes.resize(size);
  return bytes;
}

std::string encode_jpeg(const RgbImage& image) {
  jpeg_compress_struct info;
  jpeg_error_mgr errors;
  info.err = jpeg_std_error(&errors);
  jpeg_create_compress(&info);
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&info, &buffer, &size);
  info.image_width = static_cast<JDIMENSION>(image.width);
  info.image_height = static_cast<JDIMENSION>(image.height);
  info.input_components = 3;
  info.in_color_space = JCS_RGB;
  jpeg_set_defaults(&info);
  jpeg_set_quality(&info, 95, TRUE);
  jpeg_start_compress(&info, TRUE);
  while (info.next_scanline < info.image_height) {
    JSAMPROW row = const_cast<uint8_t*>(&image.pixels[static_cast<size_t>(info.next_scanline * image.width * 3)]);
    jpeg_write_scanlines(&info, &row, 1);
  }
  jpeg_finish_compress(&info);
  jpeg_destroy_compress(&info);
  std::string bytes(reinterpret_cast<char*>(buffer), size);
  std::free(buffer);
  return bytes;
}

void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

// --- smart_resize: expected values from transformers' Python smart_resize -----------------------

TEST(SmartResize, MatchesTransformersPythonValues) {
  EXPECT_EQ(smart_resize(224, 224, 32, 65536, 16777216), (ImageSize{256, 256}));  // Qwen3-VL camera frame
  EXPECT_EQ(smart_resize(480, 640, 32, 65536, 16777216), (ImageSize{480, 640}));  // left alone
  EXPECT_EQ(smart_resize(200, 300, 32, 65536, 16777216), (ImageSize{224, 320}));  // non-square, up
  EXPECT_EQ(smart_resize(1200, 1600, 28, 3136, 1003520), (ImageSize{840, 1148}));  // transformers defaults, down
  EXPECT_EQ(smart_resize(1200, 1600, 28, 3136, 200704), (ImageSize{364, 504}));
  EXPECT_EQ(smart_resize(1, 1, 28, 3136, 1003520), (ImageSize{56, 56}));  // round() gives 0, min_pixels saves it
}

TEST(SmartResize, RoundsTiesToEvenAsPython) {
  EXPECT_EQ(smart_resize(80, 48, 32, 1, 1000000000), (ImageSize{64, 64}));    // 2.5 -> 2, 1.5 -> 2
  EXPECT_EQ(smart_resize(112, 48, 32, 1, 1000000000), (ImageSize{128, 64}));  // 3.5 -> 4
}

TEST(SmartResize, RejectsZeroSidesAndExtremeAspectRatios) {
  EXPECT_NE(error_of([] { smart_resize(0, 10, 32, 1, 100); }).find("positive"), std::string::npos);
  EXPECT_NE(error_of([] { smart_resize(1, 201, 32, 1, 1 << 30); }).find("aspect ratio"), std::string::npos);
  EXPECT_EQ(smart_resize(1, 200, 32, 1, 1 << 30), (ImageSize{32, 32}));  // 200 is still allowed (Python gives 32, 32)
}

// --- the antialiased bicubic ---------------------------------------------------------------------

// 4 -> 2 pixels: scale 2, support 4; output 0 reads inputs 0..3 at distances (j + 0.5 - 1) / 2 =
// -0.25, 0.25, 0.75, 1.25 whose Keys (a = -0.5) weights 0.8671875, 0.8671875, 0.2265625, -0.0703125
// sum to 1.890625: 16, 64, 128, 240 give 43.107 -> 43; output 1 mirrors them: 175.868 -> 176.
TEST(BicubicAntialias, TwoToOneDownscaleMatchesHandDerivedWeights) {
  const RgbImage row{1, 4, {16, 16, 16, 64, 64, 64, 128, 128, 128, 240, 240, 240}};
  const RgbImage out = resize_bicubic_antialias(row, 1, 2);
  ASSERT_EQ(out.width, 2);
  for (int64_t c = 0; c < 3; ++c) {
    EXPECT_EQ(out.at(0, 0, c), 43);
    EXPECT_EQ(out.at(0, 1, c), 176);
  }
  const AxisFilter f = bicubic_antialias_filter(4, 2);
  EXPECT_EQ(f.taps, 9);
  EXPECT_EQ(f.first[0], 0);
  EXPECT_EQ(f.count[0], 4);
  // Largest weight 0.4587 -> precision 16 (round(0.4587 * 2^16) = 30060 < 2^15, times 2^17 it is not).
  EXPECT_EQ(f.precision, 16);
  EXPECT_EQ(f.weights[0], 30060);  // round(0.8671875 / 1.890625 * 2^16) = round(30059.9)
}

TEST(BicubicAntialias, SameSizeIsACopyAndConstantsStayConstant) {
  const RgbImage image = camera_like(48, 64, 3);
  EXPECT_EQ(resize_bicubic_antialias(image, 48, 64).pixels, image.pixels);
  for (uint8_t level : std::initializer_list<uint8_t>{0, 1, 128, 254, 255}) {
    const RgbImage flat{30, 50, std::vector<uint8_t>(30 * 50 * 3, level)};
    for (auto [h, w] : {std::pair<int64_t, int64_t>{64, 96}, {7, 11}, {30, 17}}) {
      const RgbImage out = resize_bicubic_antialias(flat, h, w);
      EXPECT_EQ(out.pixels, std::vector<uint8_t>(static_cast<size_t>(h * w * 3), level)) << h << "x" << w;
    }
  }
}

// The fixed-point weights of every output pixel add up to 2^precision up to their rounding.
TEST(BicubicAntialias, WeightsAreNormalizedInFixedPoint) {
  for (auto [in, out] : {std::pair<int64_t, int64_t>{224, 256}, {1600, 504}, {300, 320}, {1000, 7}}) {
    const AxisFilter f = bicubic_antialias_filter(in, out);
    for (int64_t i = 0; i < out; ++i) {
      int64_t sum = 0;
      for (int64_t j = 0; j < f.count[static_cast<size_t>(i)]; ++j) sum += f.weights[static_cast<size_t>(i * f.taps + j)];
      EXPECT_LE(std::abs(sum - (int64_t{1} << f.precision)), f.count[static_cast<size_t>(i)]) << in << "->" << out << " @" << i;
      EXPECT_GE(f.first[static_cast<size_t>(i)], 0);
      EXPECT_LE(f.first[static_cast<size_t>(i)] + f.count[static_cast<size_t>(i)], in);
    }
  }
}

// OpenCV's INTER_CUBIC (a = -0.75, no antialias) is not the processor's resize: measured here on a
// camera-like 224x224 frame going to 256x256, and on a 3.2x downscale. Both exceed the 1-level
// tolerance the processor's own filter meets (check_preprocess.py), which is why it is not used.
TEST(BicubicAntialias, OpenCvInterCubicIsFarFromIt) {
  auto max_level_difference = [](const RgbImage& image, int64_t h, int64_t w) {
    const RgbImage ours = resize_bicubic_antialias(image, h, w);
    cv::Mat source(static_cast<int>(image.height), static_cast<int>(image.width), CV_8UC3, const_cast<uint8_t*>(image.pixels.data()));
    cv::Mat theirs;
    cv::resize(source, theirs, cv::Size(static_cast<int>(w), static_cast<int>(h)), 0, 0, cv::INTER_CUBIC);
    int worst = 0;
    for (size_t k = 0; k < ours.pixels.size(); ++k) worst = std::max(worst, std::abs(int{ours.pixels[k]} - int{theirs.data[k]}));
    return worst;
  };
  const int up = max_level_difference(camera_like(224, 224, 7), 256, 256);
  const int down = max_level_difference(camera_like(1200, 1600, 9), 364, 504);
  std::printf("OpenCV INTER_CUBIC vs the processor's antialiased bicubic: 224->256 up to %d levels, 1600x1200->504x364 up to %d levels\n", up, down);
  EXPECT_GT(up, 1);
  EXPECT_GT(down, 1);
}

// --- patch order and normalization -----------------------------------------------------------------

// Each pixel's value lands at the row/column of transformers' view + permute, written here as
// the inverse mapping: (y, x, c, t) -> row = merge block (row-major), patch within it; column =
// channel, frame, patch row, patch column.
TEST(ImagePreprocess, PatchOrderIsTransformersMergeBlockOrder) {
  PreprocessorConfig config;
  config.patch_size = 2;
  config.merge_size = 2;
  config.temporal_patch_size = 2;
  config.do_resize = config.do_rescale = config.do_normalize = false;
  const int64_t h = 8, w = 12, p = 2, m = 2, t_frames = 2;
  RgbImage image{h, w, std::vector<uint8_t>(static_cast<size_t>(h * w * 3))};
  for (size_t k = 0; k < image.pixels.size(); ++k) image.pixels[k] = static_cast<uint8_t>(k % 251);
  const PreprocessedImages out = preprocess_images(config, {image});
  ASSERT_EQ(out.grid_thw, (std::vector<int64_t>{1, h / p, w / p}));
  ASSERT_EQ(out.row_size, 3 * t_frames * p * p);
  ASSERT_EQ(out.rows(), (h / p) * (w / p));
  const int64_t blocks_w = w / (p * m);
  for (int64_t y = 0; y < h; ++y) {
    for (int64_t x = 0; x < w; ++x) {
      for (int64_t c = 0; c < 3; ++c) {
        for (int64_t t = 0; t < t_frames; ++t) {
          const int64_t row = ((y / (p * m)) * blocks_w + x / (p * m)) * m * m + ((y / p) % m) * m + (x / p) % m;
          const int64_t col = ((c * t_frames + t) * p + y % p) * p + x % p;
          ASSERT_EQ(out.pixel_values[static_cast<size_t>(row * out.row_size + col)], image.at(y, x, c)) << y << "," << x;
        }
      }
    }
  }
}

// Qwen3-VL's mean = std = 0.5 fused with 1/255: (x - 127.5) / 127.5 in float32.
TEST(ImagePreprocess, FusedRescaleNormalizeAndGridOfTwoImages) {
  const PreprocessorConfig config = parse_preprocessor_config(kQwen3VlConfig, "qwen3-vl");
  const RgbImage a{256, 256, std::vector<uint8_t>(256 * 256 * 3, 0)};
  RgbImage b{256, 384, std::vector<uint8_t>(256 * 384 * 3, 255)};
  b.pixels[0] = 51;
  const PreprocessedImages out = preprocess_images(config, {a, b});
  EXPECT_EQ(out.grid_thw, (std::vector<int64_t>{1, 16, 16, 1, 16, 24}));
  ASSERT_EQ(out.rows(), 16 * 16 + 16 * 24);
  EXPECT_EQ(out.pixel_values.front(), -1.0f);
  EXPECT_EQ(out.pixel_values[static_cast<size_t>(256 * out.row_size)], (51.0f - 127.5f) / 127.5f);  // b's first pixel, R
  EXPECT_EQ(out.pixel_values.back(), 1.0f);
}

TEST(ImagePreprocess, RejectsEmptyImagesAndUnpatchableSizes) {
  PreprocessorConfig config;
  EXPECT_NE(error_of([&] { preprocess_images(config, {RgbImage{}}); }).find("image 0 is empty"), std::string::npos);
  config.do_resize = false;
  const RgbImage odd{30, 56, std::vector<uint8_t>(30 * 56 * 3)};
  EXPECT_NE(error_of([&] { preprocess_images(config, {odd}); }).find("multiples of patch_size * merge_size = 28"), std::string::npos);
}

// --- preprocessor_config.json ----------------------------------------------------------------------

TEST(PreprocessorConfigFile, ReadsQwen3VlAndDefaults) {
  const PreprocessorConfig qwen = parse_preprocessor_config(kQwen3VlConfig, "qwen3-vl");
  EXPECT_EQ(qwen.min_pixels, 65536);
  EXPECT_EQ(qwen.max_pixels, 16777216);
  EXPECT_EQ(qwen.patch_size, 16);
  EXPECT_EQ(qwen.image_std[2], 0.5f);
  const PreprocessorConfig defaults = parse_preprocessor_config("{}", "empty");
  EXPECT_EQ(defaults.min_pixels, 3136);
  EXPECT_EQ(defaults.max_pixels, 1003520);
  EXPECT_EQ(defaults.patch_size, 14);
  EXPECT_EQ(defaults.image_mean[0], 0.48145466f);
  const PreprocessorConfig override = parse_preprocessor_config(
      R"({"size": {"shortest_edge": 100, "longest_edge": 200}, "min_pixels": 4096, "max_pixels": 8192})", "override");
  EXPECT_EQ(override.min_pixels, 4096);  // min_pixels / max_pixels win over size, as in transformers
  EXPECT_EQ(override.max_pixels, 8192);
}

TEST(PreprocessorConfigFile, BadValuesAreNamedErrors) {
  auto error = [](const std::string& text) { return error_of([&] { parse_preprocessor_config(text, "cfg.json"); }); };
  EXPECT_NE(error("{").find("cfg.json: not valid JSON"), std::string::npos);
  EXPECT_NE(error(R"({"patch_size": "16"})").find("patch_size must be an integer"), std::string::npos);
  EXPECT_NE(error(R"({"patch_size": 0})").find("patch_size must be positive"), std::string::npos);
  EXPECT_NE(error(R"({"merge_size": -2})").find("merge_size must be positive"), std::string::npos);
  EXPECT_NE(error(R"({"image_std": [0.5, 0, 0.5]})").find("image_std[1] must be positive"), std::string::npos);
  EXPECT_NE(error(R"({"image_mean": [0.5, 0.5]})").find("image_mean must be a number or a list of 3"), std::string::npos);
  EXPECT_NE(error(R"({"resample": 2})").find("resample 2 is not supported"), std::string::npos);
  EXPECT_NE(error(R"({"size": {"height": 224}})").find("size must contain 'shortest_edge'"), std::string::npos);
  EXPECT_NE(error(R"({"min_pixels": 9000, "max_pixels": 100})").find("min_pixels 9000 exceeds max_pixels 100"), std::string::npos);
  ScratchDir dir;
  EXPECT_NE(error_of([&] { read_preprocessor_config(dir.path()); }).find("preprocessor_config.json not found"), std::string::npos);
}

// --- image files -------------------------------------------------------------------------------------

TEST(ImageFile, DecodesPngAndJpegAndCompositesAlphaOnWhite) {
  const RgbImage image = camera_like(40, 56, 5);
  const RgbImage png = decode_image(encode_png(image), "a.png");
  EXPECT_EQ(png.pixels, image.pixels);
  const RgbImage jpeg = decode_image(encode_jpeg(image), "a.jpg");
  ASSERT_EQ(jpeg.height, 40);
  ASSERT_EQ(jpeg.width, 56);
  double error = 0;
  for (size_t k = 0; k < image.pixels.size(); ++k) error += std::abs(int{jpeg.pixels[k]} - int{image.pixels[k]});
  EXPECT_LT(error / static_cast<double>(image.pixels.size()), 4.0);  // quality 95: a lossy but faithful copy
  // Transparent pixels become white; half transparency mixes with white as PIL's alpha_composite.
  EXPECT_EQ(decode_image(encode_png(image, true, 0), "clear.png").pixels, std::vector<uint8_t>(image.pixels.size(), 255));
  const RgbImage half = decode_image(encode_png(image, true, 128), "half.png");
  for (size_t k = 0; k < image.pixels.size(); ++k) {
    EXPECT_NEAR(half.pixels[k], (image.pixels[k] * 128 + 255 * 127) / 255.0, 1.0);
  }
}

TEST(ImageFile, TruncatedEmptyAndForeignFilesAreNamedErrors) {
  const std::string png = encode_png(camera_like(64, 64, 1));
  const std::string jpeg = encode_jpeg(camera_like(64, 64, 1));
  EXPECT_NE(error_of([&] { decode_image(png.substr(0, png.size() / 2), "cut.png"); }).find("cut.png: truncated or corrupt PNG"),
            std::string::npos);
  EXPECT_NE(error_of([&] { decode_image(png.substr(0, 20), "head.png"); }).find("head.png: not a readable PNG"), std::string::npos);
  EXPECT_NE(error_of([&] { decode_image(jpeg.substr(0, jpeg.size() / 2), "cut.jpg"); }).find("cut.jpg: truncated or corrupt JPEG"),
            std::string::npos);
  EXPECT_NE(error_of([] { decode_image("hello, world", "notes.txt"); }).find("notes.txt: not a PNG or JPEG image"), std::string::npos);
  EXPECT_NE(error_of([] { decode_image("", "zero.png"); }).find("zero.png: the file is empty"), std::string::npos);
  EXPECT_NE(error_of([] { read_image_file("/nonexistent/frame.png"); }).find("cannot open image file"), std::string::npos);
}

TEST(ClientResize, ParsesFlagsAndResizesWithOpenCv) {
  int64_t w = 0, h = 0;
  parse_resize_spec("224x160", w, h);
  EXPECT_EQ(w, 224);
  EXPECT_EQ(h, 160);
  for (const char* bad : {"224", "x224", "224x", "0x10", "10x-1", "224x224x3", "axb"}) {
    EXPECT_NE(error_of([&] { parse_resize_spec(bad, w, h); }).find("--resize must be"), std::string::npos) << bad;
  }
  EXPECT_NE(error_of([] { parse_client_interpolation("nearest"); }).find("area or bicubic"), std::string::npos);
  const RgbImage flat{480, 640, std::vector<uint8_t>(480 * 640 * 3, 77)};
  const RgbImage small = client_resize(flat, 224, 224, ClientInterpolation::kArea);
  EXPECT_EQ(small.pixels, std::vector<uint8_t>(224 * 224 * 3, 77));
}

// --- the command ---------------------------------------------------------------------------------------

struct CliFixture : ::testing::Test {
  ScratchDir dir;
  std::string model = dir.file("model");
  void SetUp() override {
    std::filesystem::create_directories(model);
    write_file(model + "/preprocessor_config.json", kQwen3VlConfig);
    write_file(dir.file("frame.png"), encode_png(camera_like(480, 640, 2)));
    write_file(dir.file("small.jpg"), encode_jpeg(camera_like(224, 224, 4)));
  }
};

TEST_F(CliFixture, WritesPixelValuesAndGridsInOrder) {
  const std::string out = dir.file("out.safetensors");
  const auto result = test::run_cli("preprocess " + model + " --image " + dir.file("small.jpg") + " --image " +
                                    dir.file("frame.png") + " -o " + out);
  ASSERT_EQ(result.exit_code, 0) << result.output;
  const auto tensors = read_tensor_file(out);
  EXPECT_EQ(tensors.at("image_grid_thw").i64, (std::vector<int64_t>{1, 16, 16, 1, 30, 40}));
  EXPECT_EQ(tensors.at("pixel_values").shape, (std::vector<int64_t>{16 * 16 + 30 * 40, 3 * 2 * 16 * 16}));
}

TEST_F(CliFixture, ClientResizeToStarVlaFrames) {
  const std::string out = dir.file("out.safetensors");
  const auto result = test::run_cli("preprocess " + model + " --image " + dir.file("frame.png") +
                                    " --resize 224x224 --interpolation area -o " + out);
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_EQ(read_tensor_file(out).at("image_grid_thw").i64, (std::vector<int64_t>{1, 16, 16}));  // 224 -> 256
}

TEST_F(CliFixture, BadInputExitsTwoAndLeavesNoFile) {
  const std::string out = dir.file("out.safetensors");
  const std::string png = encode_png(camera_like(64, 64, 1));
  write_file(dir.file("cut.png"), png.substr(0, png.size() - 40));
  write_file(dir.file("notes.png"), "not an image");
  write_file(dir.file("empty.png"), "");
  const std::string good = " --image " + dir.file("frame.png");
  for (const std::string& args : {good + " --image " + dir.file("cut.png"), good + " --image " + dir.file("notes.png"),
                                  good + " --image " + dir.file("empty.png"), good + " --resize 224by224",
                                  good + " --resize 224x224 --interpolation nearest"}) {
    const auto result = test::run_cli("preprocess " + model + args + " -o " + out);
    EXPECT_EQ(result.exit_code, 2) << args << "\n" << result.output;
    EXPECT_NE(result.output.find("error"), std::string::npos) << result.output;
    EXPECT_FALSE(std::filesystem::exists(out)) << args;
  }
  write_file(model + "/preprocessor_config.json", R"({"patch_size": 0})");
  const auto result = test::run_cli("preprocess " + model + good + " -o " + out);
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("patch_size must be positive"), std::string::npos) << result.output;
  EXPECT_FALSE(std::filesystem::exists(out));
}

// --- run --image and --instruction -------------------------------------------------------------------

// The tiny Qwen3-VL synth's tower (patch 4, merge 2, temporal 2) with a processor that leaves a
// 16x16 frame as it is: grid 1x4x4, 4 merged image tokens.
constexpr const char* kTinyProcessor =
    R"({"patch_size": 4, "merge_size": 2, "temporal_patch_size": 2, "min_pixels": 256, "max_pixels": 65536,
        "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5]})";

TEST(RunImages, ImageFlagEqualsThePreprocessedInputs) {
  ScratchDir dir;
  const std::string hf = dir.file("hf");
  ASSERT_EQ(test::run_cli("synth --preset tiny --arch qwen3-vl --dtype f32 --seed 3 -o " + hf).exit_code, 0);
  write_file(hf + "/preprocessor_config.json", kTinyProcessor);
  write_file(dir.file("a.png"), encode_png(camera_like(16, 16, 5)));
  const std::string tokens = "1,2,252,253,253,253,253,5,6";
  const auto shortcut = test::run_cli("run " + hf + " --image " + dir.file("a.png") + " --tokens " + tokens + " -o " + dir.file("a.safetensors"));
  ASSERT_EQ(shortcut.exit_code, 0) << shortcut.output;

  auto inputs = image_file_inputs(policy_assets(hf, ""), {dir.file("a.png")});
  inputs["input_ids"] = HostTensor::ints({9}, {1, 2, 252, 253, 253, 253, 253, 5, 6});
  write_tensor_file(dir.file("in.safetensors"), inputs);
  ASSERT_EQ(test::run_cli("run " + hf + " --inputs " + dir.file("in.safetensors") + " -o " + dir.file("b.safetensors")).exit_code, 0);
  const auto a = read_tensor_file(dir.file("a.safetensors")), b = read_tensor_file(dir.file("b.safetensors"));
  EXPECT_EQ(a.at("logits").f32, b.at("logits").f32);
  EXPECT_EQ(a.at("image_embeds").f32, b.at("image_embeds").f32);

  const auto no_assets = test::run_cli("run " + dir.file("b.safetensors") + " --image " + dir.file("a.png") + " --tokens 1 -o " + dir.file("c.safetensors"));
  EXPECT_EQ(no_assets.exit_code, 2);
  EXPECT_NE(no_assets.output.find("--assets"), std::string::npos) << no_assets.output;
  EXPECT_FALSE(std::filesystem::exists(dir.file("c.safetensors")));
}

TEST(RunImages, InstructionIdsAreThePromptThenTheLoopPlaceholders) {
  ScratchDir dir;
  const std::string hf = dir.file("hf"), assets = dir.file("assets");
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kF32, 1}, hf);
  ConvertOptions convert;
  convert.spec.anchor_layers = 1;
  convert.spec.loop_layers = 1;
  convert.spec.iterations = 2;
  convert_checkpoint(hf, dir.file("loop.safetensors"), convert);
  std::filesystem::create_directories(assets);
  std::filesystem::copy_file(test::data_path("tokenizer-qwen3/tokenizer.json"), assets + "/tokenizer.json");
  write_file(assets + "/preprocessor_config.json", kTinyProcessor);

  const Graph graph = load_graph(dir.file("loop.safetensors"));
  const HostTensor grid = HostTensor::ints({2, 3}, {1, 4, 4, 1, 8, 4});
  const std::string text = "put the red block in the bowl";
  const HostTensor ids = instruction_input_ids(graph, policy_assets(dir.file("loop.safetensors"), assets), text, &grid);

  const auto words = tokenizer::Tokenizer::load(assets);
  const std::vector<int64_t> pads{4, 8};
  const std::vector<int32_t> prompt = words.encode(tokenizer::render_qwen3_vl_prompt(text, pads));
  const int64_t vocab = synth_preset_config("tiny", "qwen3").decoder.vocab_size;
  std::vector<int64_t> expected(prompt.begin(), prompt.end());
  expected.insert(expected.end(), 8, vocab - 2);  // the default action placeholder, 8 times
  expected.insert(expected.end(), 3, vocab - 1);  // the default sufficiency placeholder, 3 times
  EXPECT_EQ(ids.i64, expected);

  const HostTensor odd = HostTensor::ints({1, 3}, {1, 3, 4});
  EXPECT_NE(error_of([&] { instruction_input_ids(graph, policy_assets(dir.file("loop.safetensors"), assets), text, &odd); }).find("multiples of the merge size"), std::string::npos);
}

}  // namespace
}  // namespace loopvla
