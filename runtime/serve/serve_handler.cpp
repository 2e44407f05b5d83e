#include "runtime/serve/serve_handler.h"

#include <cstring>

namespace loopvla::serve {
namespace {
template <typename T>
void assign_elements(NamedArray& array, std::span<const T> values, std::span<const std::int64_t> shape) {
  array.shape.assign(shape.begin(), shape.end());
  array.bytes.resize(values.size_bytes());
  if (!values.empty()) std::memcpy(array.bytes.data(), values.data(), values.size_bytes());
}
}  // namespace

void NamedArray::assign_f32(std::span<const float> values, std::span<const std::int64_t> new_shape) {
  dtype = ArrayDType::f32;
  assign_elements(*this, values, new_shape);
}

void NamedArray::assign_i32(std::span<const std::int32_t> values, std::span<const std::int64_t> new_shape) {
  dtype = ArrayDType::i32;
  assign_elements(*this, values, new_shape);
}

NamedArray& ServeResult::extra(std::string_view name) {
  for (NamedArray& array : extras) {
    if (array.name == name) return array;
  }
  extras.emplace_back().name = name;
  return extras.back();
}

}  // namespace loopvla::serve
