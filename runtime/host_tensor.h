// A tensor the interpreter reads or produces: f32 or i64 values with a concrete shape.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "runtime/dtype.h"

namespace loopvla {

struct HostTensor {
  DType dtype = DType::kF32;  // kF32 or kI64
  std::vector<int64_t> shape;
  std::vector<float> f32;
  std::vector<int64_t> i64;

  static HostTensor floats(std::vector<int64_t> shape, std::vector<float> values);
  static HostTensor ints(std::vector<int64_t> shape, std::vector<int64_t> values);
  int64_t element_count() const;
};

// The number of elements of a tensor of this shape (1 for a scalar).
int64_t element_count(const std::vector<int64_t>& shape);
std::string shape_string(const std::vector<int64_t>& shape);

}  // namespace loopvla
