#include "runtime/io/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "runtime/error.h"
#include "runtime/mapped_file.h"

namespace loopvla {
namespace {

constexpr size_t kBufferBytes = size_t{1} << 20;

}  // namespace

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)) {
  temp_path_ = path_ + ".tmp." + std::to_string(::getpid());
  fd_ = ::open(temp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) throw InputError(path_ + ": cannot create output: " + std::strerror(errno));
  buffer_.reserve(kBufferBytes);
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(temp_path_.c_str());
  }
}

void AtomicFile::fail(const char* what) const { throw InputError(path_ + ": " + what + ": " + std::strerror(errno)); }

void AtomicFile::flush_buffer() {
  size_t done = 0;
  while (done < buffer_.size()) {
    const ssize_t n = ::write(fd_, buffer_.data() + done, buffer_.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) fail("write failed");
    done += static_cast<size_t>(n);
  }
  buffer_.clear();
}

void AtomicFile::write(std::span<const std::byte> bytes) {
  written_ += bytes.size();
  if (buffer_.size() + bytes.size() > kBufferBytes) flush_buffer();
  if (bytes.size() >= kBufferBytes) {
    buffer_.assign(bytes.begin(), bytes.end());
    flush_buffer();
    return;
  }
  buffer_.insert(buffer_.end(), bytes.begin(), bytes.end());
}

void AtomicFile::write(std::string_view text) { write(std::as_bytes(std::span(text.data(), text.size()))); }

void AtomicFile::copy_from(const MappedFile& source, uint64_t offset, uint64_t size) {
  flush_buffer();
  written_ += size;
  auto in_offset = static_cast<loff_t>(offset);
  uint64_t left = size;
  while (left > 0) {
    const ssize_t n = ::copy_file_range(source.fd(), &in_offset, fd_, nullptr, static_cast<size_t>(left), 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // not supported here (or a short source): finish through user memory
    left -= static_cast<uint64_t>(n);
  }
  if (left == 0) return;
  std::vector<std::byte> chunk(kBufferBytes);
  source.stream(static_cast<uint64_t>(in_offset), left, chunk, [&](std::span<const std::byte> part) {
    buffer_.assign(part.begin(), part.end());
    flush_buffer();
  });
}

void AtomicFile::commit() {
  flush_buffer();
  const bool closed = ::close(fd_) == 0;
  fd_ = -1;
  if (!closed || std::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    const int err = errno;
    ::unlink(temp_path_.c_str());
    errno = err;
    fail("cannot finish output");
  }
}

void write_text_file(const std::string& path, std::string_view text) {
  AtomicFile out(path);
  out.write(text);
  out.commit();
}

}  // namespace loopvla
