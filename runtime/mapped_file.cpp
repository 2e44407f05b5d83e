#include "runtime/mapped_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "runtime/error.h"

namespace loopvla {

MappedFile::MappedFile(const std::string& path) : path_(path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw InputError(path + ": cannot open: " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);  // fd_ is not set yet: the destructor does not run for a throwing constructor
    throw InputError(path + ": not a regular file");
  }
  size_ = static_cast<size_t>(st.st_size);
  if (size_ > 0) {
    void* p = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (p == MAP_FAILED) {
      const int err = errno;
      ::close(fd);
      fd_ = -1;
      throw InputError(path + ": cannot map: " + std::strerror(err));
    }
    data_ = static_cast<const std::byte*>(p);
  }
  fd_ = fd;
}

MappedFile::~MappedFile() {
  if (data_ != nullptr) ::munmap(const_cast<std::byte*>(data_), size_);
  ::close(fd_);
}

void MappedFile::stream(uint64_t offset, uint64_t size, std::vector<std::byte>& buffer,
                        const std::function<void(std::span<const std::byte>)>& consume) const {
  while (size > 0) {
    const size_t want = static_cast<size_t>(std::min<uint64_t>(size, buffer.size()));
    size_t got = 0;
    while (got < want) {
      const ssize_t n = ::pread(fd_, buffer.data() + got, want - got, static_cast<off_t>(offset + got));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw InputError(path_ + ": read failed at byte " + std::to_string(offset + got) + ": " + (n < 0 ? std::strerror(errno) : "unexpected end of file"));
      got += static_cast<size_t>(n);
    }
    consume(std::span<const std::byte>(buffer.data(), want));
    offset += want;
    size -= want;
  }
}

void MappedFile::advise_sequential() const {
  if (data_ == nullptr) return;
  void* start = const_cast<std::byte*>(data_);
  ::madvise(start, size_, MADV_SEQUENTIAL);
  ::madvise(start, size_, MADV_WILLNEED);
}

}  // namespace loopvla
