// A read-only memory map of a whole file. Tensors point into it; nothing is copied.
#pragma once

#include <cstddef>
#include <span>
#include <string>

namespace loopvla {

class MappedFile {
 public:
  // Throws InputError naming the path when the file cannot be opened or mapped.
  explicit MappedFile(const std::string& path);
  ~MappedFile();
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;

  std::span<const std::byte> bytes() const { return {data_, size_}; }
  const std::string& path() const { return path_; }
  // Tells the kernel the whole file will be read front to back (read-ahead, early eviction).
  void advise_sequential() const;

 private:
  std::string path_;
  const std::byte* data_ = nullptr;
  size_t size_ = 0;
};

}  // namespace loopvla
