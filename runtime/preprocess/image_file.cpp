#include "runtime/preprocess/image_file.h"

#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>

#include <jpeglib.h>
#include <jerror.h>
#include <png.h>

#include "runtime/error.h"

namespace loopvla {

namespace {

// Larger pictures are refused before any buffer is allocated (a corrupt header must not cost
// gigabytes): 2^28 pixels is a 16k x 16k frame.
constexpr int64_t kMaxPixels = int64_t{1} << 28;

bool starts_with(const std::string& bytes, const char* magic, size_t size) {
  return bytes.size() >= size && std::memcmp(bytes.data(), magic, size) == 0;
}

void check_dimensions(int64_t width, int64_t height, const std::string& name) {
  if (width <= 0 || height <= 0) throw InputError(name + ": the image has zero width or height");
  if (width * height > kMaxPixels) {
    throw InputError(name + ": " + std::to_string(width) + "x" + std::to_string(height) + " is larger than 2^28 pixels");
  }
}

// PIL's Image.alpha_composite of a pixel onto opaque white (AlphaComposite.c, 7 extra bits).
uint8_t over_white(uint32_t value, uint32_t alpha) {
  if (alpha == 0) return 255;
  constexpr uint32_t kPrecision = 7;
  const uint32_t coef1 = alpha * (1u << kPrecision);
  const uint32_t coef2 = 255u * (1u << kPrecision) - coef1;
  const uint32_t mixed = value * coef1 + 255u * coef2 + (0x80u << kPrecision);
  return static_cast<uint8_t>((((mixed >> 8) + mixed) >> 8) >> kPrecision);
}

RgbImage decode_png(const std::string& bytes, const std::string& name) {
  png_image image;
  std::memset(&image, 0, sizeof image);
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_memory(&image, bytes.data(), bytes.size())) {
    throw InputError(name + ": not a readable PNG (" + image.message + ")");
  }
  std::unique_ptr<png_image, void (*)(png_image*)> guard(&image, png_image_free);
  check_dimensions(image.width, image.height, name);
  // 16-bit files are reduced to 8 bits by libpng; PIL keeps the high byte, libpng scales: they
  // may differ by one level there.
  image.format = PNG_FORMAT_RGBA;
  std::vector<uint8_t> rgba(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, rgba.data(), 0, nullptr)) {
    throw InputError(name + ": truncated or corrupt PNG (" + image.message + ")");
  }
  RgbImage out{image.height, image.width, std::vector<uint8_t>(static_cast<size_t>(image.height) * image.width * 3)};
  for (size_t i = 0, n = static_cast<size_t>(image.height) * image.width; i < n; ++i) {
    for (size_t c = 0; c < 3; ++c) out.pixels[i * 3 + c] = over_white(rgba[i * 4 + c], rgba[i * 4 + 3]);
  }
  return out;
}

// libjpeg reports errors through callbacks; error_exit must not return, so it jumps back to
// decode_jpeg. A premature end of data is only a warning to libjpeg, which fills the missing rows
// with grey and succeeds: here it is an error, as PIL's "image file is truncated". Other warnings
// (extraneous bytes before a marker, common in camera files) are ignored, as PIL ignores them.
struct JpegErrors {
  jpeg_error_mgr manager;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
};

void jpeg_fail(j_common_ptr info) {
  auto* errors = reinterpret_cast<JpegErrors*>(info->err);
  (*info->err->format_message)(info, errors->message);
  std::longjmp(errors->jump, 1);
}

void jpeg_warn(j_common_ptr info, int level) {
  if (level < 0 && info->err->msg_code == JWRN_JPEG_EOF) jpeg_fail(info);
}

// Decodes into `pixels` (sized here); returns an empty string or libjpeg's message. Only plain
// C objects live in this frame, so the longjmp skips no destructor.
std::string jpeg_decode_into(const std::string& bytes, std::vector<uint8_t>& pixels, int64_t& width, int64_t& height) {
  jpeg_decompress_struct info;
  JpegErrors errors;
  info.err = jpeg_std_error(&errors.manager);
  errors.manager.error_exit = jpeg_fail;
  errors.manager.emit_message = jpeg_warn;
  if (setjmp(errors.jump)) {
    jpeg_destroy_decompress(&info);
    return errors.message;
  }
  jpeg_create_decompress(&info);
  jpeg_mem_src(&info, reinterpret_cast<const unsigned char*>(bytes.data()), static_cast<unsigned long>(bytes.size()));
  jpeg_read_header(&info, TRUE);
  if (info.jpeg_color_space == JCS_CMYK || info.jpeg_color_space == JCS_YCCK) {
    std::snprintf(errors.message, sizeof errors.message, "CMYK JPEG images are not supported");
    jpeg_destroy_decompress(&info);
    return errors.message;
  }
  info.out_color_space = JCS_RGB;
  width = info.image_width;
  height = info.image_height;
  if (width <= 0 || height <= 0 || width * height > kMaxPixels) {
    jpeg_destroy_decompress(&info);
    return "";  // check_dimensions names the problem
  }
  pixels.resize(static_cast<size_t>(width * height * 3));
  jpeg_start_decompress(&info);
  while (info.output_scanline < info.output_height) {
    JSAMPROW row = &pixels[static_cast<size_t>(info.output_scanline) * static_cast<size_t>(width) * 3];
    jpeg_read_scanlines(&info, &row, 1);
  }
  jpeg_finish_decompress(&info);
  jpeg_destroy_decompress(&info);
  return "";
}

RgbImage decode_jpeg(const std::string& bytes, const std::string& name) {
  RgbImage out;
  const std::string problem = jpeg_decode_into(bytes, out.pixels, out.width, out.height);
  if (!problem.empty()) throw InputError(name + ": truncated or corrupt JPEG (" + problem + ")");
  check_dimensions(out.width, out.height, name);
  return out;
}

}  // namespace

RgbImage decode_image(const std::string& bytes, const std::string& name) {
  if (bytes.empty()) throw InputError(name + ": the file is empty");
  if (starts_with(bytes, "\x89PNG\r\n\x1a\n", 8)) return decode_png(bytes, name);
  if (starts_with(bytes, "\xff\xd8\xff", 3)) return decode_jpeg(bytes, name);
  throw InputError(name + ": not a PNG or JPEG image");
}

RgbImage read_image_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot open image file " + path);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError("cannot read image file " + path);
  return decode_image(bytes, path);
}

}  // namespace loopvla
