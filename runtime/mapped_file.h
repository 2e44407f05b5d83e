// A read-only memory map of a whole file. Tensors point into it; nothing is copied.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <vector>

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
  int fd() const { return fd_; }
  // Tells the kernel the whole file will be read front to back (read-ahead, early eviction).
  void advise_sequential() const;

  // Reads bytes [offset, offset + size) with pread into `buffer` (its size is the chunk size) and
  // hands each chunk to `consume`. For one pass over gigabytes this beats touching the mapping:
  // every 4 KiB page mapped costs a page-table update, which on virtual machines costs more than
  // the copy out of the page cache (measured 4x; see bench/inspect_check_values.sh).
  void stream(uint64_t offset, uint64_t size, std::vector<std::byte>& buffer,
              const std::function<void(std::span<const std::byte>)>& consume) const;

 private:
  std::string path_;
  const std::byte* data_ = nullptr;
  size_t size_ = 0;
  int fd_ = -1;
};

}  // namespace loopvla
