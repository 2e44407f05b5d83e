#include "interpreter/bf16_weights.h"

#include <algorithm>
#include <cstring>
#include <exception>
#include <new>

#include <sys/mman.h>

#include "runtime/dtype.h"
#include "runtime/kernels.h"
#include "runtime/mapped_file.h"

namespace loopvla {
namespace {

// Rows [first, first + count) of `weight` (row bytes `row_bytes`) into `rows`, from the file when
// there is one (pread), else from the bytes in memory.
void read_rows(const WeightRef& weight, int64_t first, int64_t count, int64_t row_bytes, std::vector<std::byte>& rows) {
  const std::span<const std::byte> bytes = resident_bytes(weight);
  const auto begin = static_cast<size_t>(first * row_bytes), size = static_cast<size_t>(count * row_bytes);
  rows.resize(size);
  if (weight.file == nullptr) {
    std::memcpy(rows.data(), bytes.data() + begin, size);
    return;
  }
  const auto offset = static_cast<uint64_t>(bytes.data() - weight.file->bytes().data()) + begin;
  // The buffer is the range's size, so stream reads it in one chunk, into `rows` itself.
  weight.file->stream(offset, size, rows, [](std::span<const std::byte>) {});
}

constexpr size_t kHugePage = size_t{2} << 20;

}  // namespace

PackedBuffer::PackedBuffer(size_t elements) : bytes_((std::max<size_t>(elements, 1) * sizeof(uint16_t) + kHugePage - 1) / kHugePage * kHugePage) {
  void* p = ::mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (p == MAP_FAILED) throw std::bad_alloc();
  ::madvise(p, bytes_, MADV_HUGEPAGE);  // a hint: without THP the pages are simply 4 KiB
  data_ = static_cast<uint16_t*>(p);
}

PackedBuffer::~PackedBuffer() {
  if (data_ != nullptr) ::munmap(data_, bytes_);
}

PackedBuffer::PackedBuffer(PackedBuffer&& other) noexcept : data_(other.data_), bytes_(other.bytes_) { other.data_ = nullptr; }

namespace {

}  // namespace

PackedBuffer pack_bf16_weight(const WeightRef& weight, ThreadPool* pool) {
  const int64_t out = weight.shape[0], in = weight.shape[1];
  const int64_t panels = (out + kernels::kLinearPanel - 1) / kernels::kLinearPanel;
  PackedBuffer packed(static_cast<size_t>(kernels::packed_bf16_linear_elements(out, in)));
  std::vector<std::exception_ptr> errors(static_cast<size_t>(pool != nullptr ? pool->size() : 1));
  parallel_for(pool, panels, [&](int64_t begin, int64_t end, int thread) {
    try {
      std::vector<std::byte> rows;
      std::vector<uint16_t> bits;
      for (int64_t p = begin; p < end; ++p) {
        const int64_t first = p * kernels::kLinearPanel, count = std::min(kernels::kLinearPanel, out - first);
        read_rows(weight, first, count, in * 2, rows);
        bits.resize(static_cast<size_t>(count * in));
        std::memcpy(bits.data(), rows.data(), rows.size());  // the file's bytes may be unaligned for uint16_t
        kernels::pack_bf16_linear_weights(bits.data(), count, in, packed.data() + kernels::packed_bf16_linear_elements(first, in));
      }
    } catch (...) {
      errors[static_cast<size_t>(thread)] = std::current_exception();  // parallel_for's jobs must not throw
    }
  });
  for (const std::exception_ptr& e : errors) {
    if (e) std::rethrow_exception(e);
  }
  return packed;
}

void gather_bf16_rows(const WeightRef& table, const int64_t* ids, int64_t count, float* y) {
  const int64_t hidden = table.shape[1];
  const std::byte* bytes = resident_bytes(table).data();
  for (int64_t i = 0; i < count; ++i) {
    convert_to_f32(DType::kBF16, bytes + ids[i] * hidden * 2, y + i * hidden, static_cast<size_t>(hidden));
  }
}

}  // namespace loopvla
