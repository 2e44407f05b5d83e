#include "runtime/serve/example_batch.h"

#include <limits>
#include <string>

#include "runtime/error.h"
#include "runtime/serve/msgpack_codec.h"

namespace loopvla::serve {
namespace {

std::string example_path(std::size_t example) { return "examples[" + std::to_string(example) + "]"; }

std::string image_path(std::size_t example, std::size_t view) {
  return example_path(example) + ".image[" + std::to_string(view) + "]";
}

std::string shape_text(const NdArrayView& array) {
  std::string text = "[";
  for (int d = 0; d < array.rank; ++d) text += (d ? "," : "") + std::to_string(array.shape[d]);
  return text + "]";
}

ImageView read_image(const msgpack::object& object, const ServeSpec& spec, std::size_t example, std::size_t view) {
  if (!is_ndarray(object)) {
    throw InputError(image_path(example, view) + " is a " + std::string(type_name(object)) +
                     ", not an ndarray (a msgpack-numpy map of __ndarray__, data, dtype, shape)");
  }
  NdArrayView array;
  try {
    array = read_ndarray(object);
  } catch (const InputError& error) {
    throw InputError(image_path(example, view) + ": " + error.what());
  }
  if (!is_uint8_dtype(array.dtype)) {
    throw InputError(image_path(example, view) + " has dtype '" + std::string(array.dtype) +
                     "', the policy needs uint8 ('|u1')");
  }
  constexpr std::int64_t kMaxExtent = std::numeric_limits<int>::max();
  if (array.rank != 3 || array.shape[2] != 3 || array.shape[0] < 1 || array.shape[1] < 1 ||
      array.shape[0] > kMaxExtent || array.shape[1] > kMaxExtent) {
    throw InputError(image_path(example, view) + " has shape " + shape_text(array) +
                     ", the policy needs H x W x 3 (RGB)");
  }
  ImageView image{static_cast<int>(array.shape[0]), static_cast<int>(array.shape[1]), array.data.data()};
  if ((spec.height != 0 && image.height != spec.height) || (spec.width != 0 && image.width != spec.width)) {
    throw InputError(image_path(example, view) + " is " + std::to_string(image.height) + "x" +
                     std::to_string(image.width) + " (HxW), the policy needs " + std::to_string(spec.height) + "x" +
                     std::to_string(spec.width));
  }
  return image;
}

void read_images(const msgpack::object& images, const ServeSpec& spec, std::size_t example, ServeExample& out) {
  if (images.type != msgpack::type::ARRAY) {
    throw InputError(example_path(example) + ".image is a " + std::string(type_name(images)) +
                     ", not a list of images (the policy needs " + std::to_string(spec.views) + " per example)");
  }
  if (images.via.array.size != static_cast<std::uint32_t>(spec.views)) {
    throw InputError(example_path(example) + ".image has " + std::to_string(images.via.array.size) +
                     " images, the policy needs " + std::to_string(spec.views));
  }
  out.images.resize(images.via.array.size);
  for (std::uint32_t v = 0; v < images.via.array.size; ++v) {
    out.images[v] = read_image(images.via.array.ptr[v], spec, example, v);
  }
}

void read_example(const msgpack::object& object, const ServeSpec& spec, std::size_t example, ServeExample& out) {
  if (object.type != msgpack::type::MAP) {
    throw InputError(example_path(example) + " is a " + std::string(type_name(object)) +
                     ", not a map of 'image' and 'lang'");
  }
  const msgpack::object* images = find_key(object, "image");
  if (images == nullptr) throw InputError(example_path(example) + " has no 'image'");
  const msgpack::object* lang = find_key(object, "lang");
  if (lang == nullptr) throw InputError(example_path(example) + " has no 'lang'");
  std::optional<std::string_view> text = as_bytes(*lang);
  if (!text) {
    throw InputError(example_path(example) + ".lang is a " + std::string(type_name(*lang)) + ", not a string");
  }
  read_images(*images, spec, example, out);
  out.lang.assign(*text);
}

}  // namespace

void ExampleBatch::read(const msgpack::object& message, const ServeSpec& spec) {
  count_ = 0;
  const msgpack::object* examples = find_key(message, "examples");
  if (examples == nullptr) {
    throw InputError("message has no 'examples' (an infer request is {\"examples\": [{\"image\": [...], \"lang\": ...}]})");
  }
  if (examples->type != msgpack::type::ARRAY) {
    throw InputError("'examples' is a " + std::string(type_name(*examples)) + ", not a list");
  }
  if (examples->via.array.size == 0) throw InputError("'examples' is empty");
  if (pool_.size() < examples->via.array.size) pool_.resize(examples->via.array.size);
  for (std::uint32_t i = 0; i < examples->via.array.size; ++i) {
    read_example(examples->via.array.ptr[i], spec, i, pool_[i]);
  }
  count_ = examples->via.array.size;
}

}  // namespace loopvla::serve
