// Safetensors reading: a header parser that trusts nothing, over a memory-mapped file.
//
// Layout: u64 little-endian header length N, N bytes of UTF-8 JSON, then the data buffer.
// The JSON maps tensor names to {"dtype", "shape", "data_offsets": [begin, end]} (offsets relative
// to the data buffer) and may hold "__metadata__": {string: string}. Every rule of the reference
// implementation is checked; each violation is a distinct error naming the file, tensor and rule.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <unordered_map>
#include <vector>

#include "runtime/dtype.h"
#include "runtime/mapped_file.h"

namespace loopvla {

inline constexpr uint64_t kMaxSafetensorsHeader = 100'000'000;

struct TensorInfo {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;  // empty for a scalar
  uint64_t begin = 0;          // byte offsets into the data buffer
  uint64_t end = 0;

  uint64_t byte_size() const { return end - begin; }
  int64_t element_count() const;
};

// The parsed header of one safetensors file. Tensors are kept in data-offset order.
struct SafetensorsHeader {
  std::vector<TensorInfo> tensors;
  std::map<std::string, std::string> metadata;
  uint64_t data_start = 0;  // 8 + N: where the data buffer begins in the file
  std::unordered_map<std::string, size_t> index;  // name -> position in `tensors`

  const TensorInfo* find(const std::string& name) const;
};

// Parses and validates the whole file image `file`. `label` names the file in errors.
// Throws InputError. Exposed separately from the mmap so the fuzzer can drive it.
SafetensorsHeader parse_safetensors(std::span<const std::byte> file, const std::string& label);

class SafetensorsFile {
 public:
  explicit SafetensorsFile(const std::string& path);

  const std::string& path() const { return map_->path(); }
  const SafetensorsHeader& header() const { return header_; }
  const std::vector<TensorInfo>& tensors() const { return header_.tensors; }
  const std::map<std::string, std::string>& metadata() const { return header_.metadata; }
  const TensorInfo* find(const std::string& name) const { return header_.find(name); }
  std::span<const std::byte> data(const TensorInfo& t) const;
  uint64_t file_size() const { return map_->bytes().size(); }
  const MappedFile& mapping() const { return *map_; }

 private:
  std::unique_ptr<MappedFile> map_;
  SafetensorsHeader header_;
};

}  // namespace loopvla
