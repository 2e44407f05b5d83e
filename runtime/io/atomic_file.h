// Output files are written under a temporary name and renamed into place on commit(), so a failed
// run never leaves a partial file behind.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace loopvla {

class MappedFile;

class AtomicFile {
 public:
  explicit AtomicFile(std::string path);  // throws InputError when the temporary cannot be created
  ~AtomicFile();                          // removes the temporary unless committed
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  // Appending (buffered).
  void write(std::span<const std::byte> bytes);
  void write(std::string_view text);
  // Reserves `size` bytes at the end for positional writes and returns where they start.
  uint64_t reserve(uint64_t size);

  // Positional writes into reserved space, unbuffered; several threads may write disjoint ranges.
  void write_at(uint64_t at, std::span<const std::byte> bytes) const;
  // copy_file_range (pread/write where the kernel cannot): a checkpoint's retained tensors cost
  // neither page faults on the mapping nor a copy through user memory.
  void copy_at(uint64_t at, const MappedFile& source, uint64_t offset, uint64_t size) const;

  void commit();  // flush, close, rename over `path`

 private:
  void flush_buffer();
  [[noreturn]] void fail(const char* what) const;

  std::string path_;
  std::string temp_path_;
  int fd_ = -1;
  std::vector<std::byte> buffer_;
  uint64_t written_ = 0;  // bytes appended or reserved
  uint64_t flushed_ = 0;  // where the buffer's bytes go
};

// Writes `text` to `path` atomically.
void write_text_file(const std::string& path, std::string_view text);

}  // namespace loopvla
