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

void AtomicFile::write_at(uint64_t at, std::span<const std::byte> bytes) const {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::pwrite(fd_, bytes.data() + done, bytes.size() - done, static_cast<off_t>(at + done));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) fail("write failed");
    done += static_cast<size_t>(n);
  }
}

void AtomicFile::flush_buffer() {
  write_at(flushed_, buffer_);
  flushed_ += buffer_.size();
  buffer_.clear();
}

void AtomicFile::write(std::span<const std::byte> bytes) {
  if (buffer_.size() + bytes.size() > kBufferBytes) flush_buffer();
  written_ += bytes.size();
  if (bytes.size() >= kBufferBytes) {
    write_at(flushed_, bytes);  // large spans go straight to the kernel: no copy, no fresh buffer pages
    flushed_ += bytes.size();
    return;
  }
  buffer_.insert(buffer_.end(), bytes.begin(), bytes.end());
}

void AtomicFile::write(std::string_view text) { write(std::as_bytes(std::span(text.data(), text.size()))); }

uint64_t AtomicFile::reserve(uint64_t size) {
  flush_buffer();
  const uint64_t at = written_;
  written_ += size;
  flushed_ = written_;
  return at;
}

void AtomicFile::copy_at(uint64_t at, const MappedFile& source, uint64_t offset, uint64_t size) const {
  auto in_offset = static_cast<loff_t>(offset);
  auto out_offset = static_cast<loff_t>(at);
  uint64_t left = size;
  while (left > 0) {
    const ssize_t n = ::copy_file_range(source.fd(), &in_offset, fd_, &out_offset, static_cast<size_t>(left), 0);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // not supported here (or a short source): finish through user memory
    left -= static_cast<uint64_t>(n);
  }
  if (left == 0) return;
  std::vector<std::byte> chunk(kBufferBytes);
  source.stream(static_cast<uint64_t>(in_offset), left, chunk, [&](std::span<const std::byte> part) {
    write_at(static_cast<uint64_t>(out_offset), part);
    out_offset += static_cast<loff_t>(part.size());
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
