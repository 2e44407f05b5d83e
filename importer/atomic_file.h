// Output files are written under a temporary name and renamed into place on commit(), so a failed
// run never leaves a partial file behind.
#pragma once

#include <cstdio>
#include <span>
#include <string>

namespace loopvla {

class AtomicFile {
 public:
  explicit AtomicFile(std::string path);  // throws InputError when the temporary cannot be created
  ~AtomicFile();                          // removes the temporary unless committed
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void write(std::span<const std::byte> bytes);
  void write(std::string_view text);
  uint64_t bytes_written() const { return written_; }
  void commit();  // flush, close, rename over `path`

 private:
  std::string path_;
  std::string temp_path_;
  std::FILE* file_ = nullptr;
  uint64_t written_ = 0;
};

// Writes `text` to `path` atomically.
void write_text_file(const std::string& path, std::string_view text);

}  // namespace loopvla
