#include "runtime/serve/serve_handler.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace loopvla::serve {
namespace {

std::size_t element_count(std::span<const std::int64_t> shape) {
  std::size_t count = 1;
  for (std::int64_t extent : shape) {
    if (extent < 0) throw std::invalid_argument("NamedArray shape has a negative extent " + std::to_string(extent));
    count *= static_cast<std::size_t>(extent);
  }
  return count;
}

// `bytes` comes from operator new, aligned for any element type; elements are 4 bytes wide.
template <typename T>
std::span<T> resize_elements(NamedArray& array, ArrayDType dtype, std::span<const std::int64_t> shape) {
  static_assert(sizeof(T) == 4);
  std::size_t count = element_count(shape);
  array.dtype = dtype;
  array.shape.assign(shape.begin(), shape.end());
  array.bytes.resize(count * sizeof(T));
  return {reinterpret_cast<T*>(array.bytes.data()), count};
}

template <typename T>
void assign_elements(std::span<T> target, std::span<const T> values, const std::string& name) {
  if (values.size() != target.size()) {
    throw std::invalid_argument("NamedArray '" + name + "': " + std::to_string(values.size()) +
                                " values for a shape of " + std::to_string(target.size()) + " elements");
  }
  std::copy(values.begin(), values.end(), target.begin());
}

}  // namespace

std::span<float> NamedArray::resize_f32(std::span<const std::int64_t> new_shape) {
  return resize_elements<float>(*this, ArrayDType::f32, new_shape);
}

std::span<std::int32_t> NamedArray::resize_i32(std::span<const std::int64_t> new_shape) {
  return resize_elements<std::int32_t>(*this, ArrayDType::i32, new_shape);
}

void NamedArray::assign_f32(std::span<const float> values, std::span<const std::int64_t> new_shape) {
  assign_elements(resize_f32(new_shape), values, name);
}

void NamedArray::assign_i32(std::span<const std::int32_t> values, std::span<const std::int64_t> new_shape) {
  assign_elements(resize_i32(new_shape), values, name);
}

NamedArray& ServeResult::extra(std::string_view name) {
  for (NamedArray& array : extras) {
    if (array.name == name) return array;
  }
  extras.emplace_back().name = name;
  return extras.back();
}

}  // namespace loopvla::serve
