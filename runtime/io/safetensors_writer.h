// Safetensors writing: tensors sorted by name, header padded to 8 bytes with spaces, metadata,
// written through an AtomicFile. Tensor data is streamed from producers, so a multi-gigabyte
// checkpoint never has to sit in memory.
#pragma once

#include <functional>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "runtime/dtype.h"
#include "runtime/io/byte_sink.h"

namespace loopvla {

class MappedFile;

struct TensorToWrite {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  BytesProducer produce;  // must emit exactly product(shape) * dtype_size bytes
  // Alternatively the bytes are a range of a file: copied kernel-side (see AtomicFile::copy_at).
  const MappedFile* source_file = nullptr;
  uint64_t source_offset = 0;
};

// A tensor whose bytes lie in `file` (a mapped checkpoint) at `bytes`.
TensorToWrite tensor_from_file(std::string name, DType dtype, std::vector<int64_t> shape, const MappedFile& file,
                               std::span<const std::byte> bytes);

// A tensor whose bytes already exist (in a mapped file or a vector that outlives the write).
TensorToWrite tensor_from_bytes(std::string name, DType dtype, std::vector<int64_t> shape, std::span<const std::byte> bytes);

// Builds the header text (JSON padded with spaces to a multiple of 8) for the given tensors,
// which must already be sorted by name.
std::string safetensors_header_text(const std::vector<TensorToWrite>& sorted,
                                    const std::map<std::string, std::string>& metadata);

void write_safetensors(const std::string& path, std::vector<TensorToWrite> tensors,
                       const std::map<std::string, std::string>& metadata = {});

}  // namespace loopvla
