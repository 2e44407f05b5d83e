#include "runtime/io/tensor_io.h"

#include <cstring>

#include "runtime/io/safetensors.h"
#include "runtime/io/safetensors_writer.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

int64_t load_integer(DType t, const std::byte* p) {
  switch (t) {
    case DType::kBool: case DType::kU8: return static_cast<int64_t>(static_cast<uint8_t>(*p));
    case DType::kI8: return static_cast<int64_t>(static_cast<int8_t>(*p));
    case DType::kU16: { uint16_t v; std::memcpy(&v, p, 2); return v; }
    case DType::kI16: { int16_t v; std::memcpy(&v, p, 2); return v; }
    case DType::kU32: { uint32_t v; std::memcpy(&v, p, 4); return v; }
    case DType::kI32: { int32_t v; std::memcpy(&v, p, 4); return v; }
    case DType::kI64: { int64_t v; std::memcpy(&v, p, 8); return v; }
    case DType::kU64: { uint64_t v; std::memcpy(&v, p, 8); return static_cast<int64_t>(v); }
    default: break;
  }
  throw std::logic_error("load_integer: not an integer dtype");
}

}  // namespace

std::map<std::string, HostTensor> read_tensor_file(const std::string& path) {
  const SafetensorsFile file(path);
  std::map<std::string, HostTensor> out;
  for (const TensorInfo& info : file.tensors()) {
    const auto bytes = file.data(info);
    const size_t n = static_cast<size_t>(info.element_count());
    if (is_float_dtype(info.dtype)) {
      std::vector<float> values(n);
      convert_to_f32(info.dtype, bytes.data(), values.data(), n);
      out[info.name] = HostTensor::floats(info.shape, std::move(values));
    } else {
      std::vector<int64_t> values(n);
      for (size_t i = 0; i < n; ++i) values[i] = load_integer(info.dtype, bytes.data() + i * dtype_size(info.dtype));
      out[info.name] = HostTensor::ints(info.shape, std::move(values));
    }
  }
  return out;
}

void write_tensor_file(const std::string& path, const std::map<std::string, HostTensor>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  std::vector<TensorToWrite> list;
  for (const auto& [name, t] : tensors) {
    const bool is_f32 = t.dtype == DType::kF32;
    const auto bytes = is_f32 ? std::as_bytes(std::span(t.f32)) : std::as_bytes(std::span(t.i64));
    list.push_back(tensor_from_bytes(name, is_f32 ? DType::kF32 : DType::kI64, t.shape, bytes));
  }
  write_safetensors(path, std::move(list), metadata);
}

}  // namespace loopvla
