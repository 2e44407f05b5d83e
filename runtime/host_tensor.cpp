#include "runtime/host_tensor.h"

namespace loopvla {

HostTensor HostTensor::floats(std::vector<int64_t> shape, std::vector<float> values) {
  HostTensor t;
  t.dtype = DType::kF32;
  t.shape = std::move(shape);
  t.f32 = std::move(values);
  return t;
}

HostTensor HostTensor::ints(std::vector<int64_t> shape, std::vector<int64_t> values) {
  HostTensor t;
  t.dtype = DType::kI64;
  t.shape = std::move(shape);
  t.i64 = std::move(values);
  return t;
}

int64_t element_count(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

int64_t HostTensor::element_count() const { return loopvla::element_count(shape); }

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

}  // namespace loopvla
