// BF16 checkpoint weights held as bf16 by the interpreter: linear weights packed once from the file
// into the bf16 pair layout (kernels::pack_bf16_linear_weights) that both the bf16 GEMM and, in
// f32 compute, the f32 GEMM read (widening as it loads), embedding rows widened to f32 only when
// gathered. Neither makes an f32 copy of a weight.
#pragma once

#include <cstdint>
#include <vector>

#include "graph/ir.h"
#include "runtime/thread_pool.h"

namespace loopvla {

// Zeroed memory for packed weights, in transparent huge pages where the kernel gives them: a 2B
// checkpoint is gigabytes, and faulting them in 4 KiB at a time (plus a vector's memset) cost
// more than half of `verify`'s time on this VM (perf: memset and the page-fault handler).
class PackedBuffer {
 public:
  explicit PackedBuffer(size_t elements);
  ~PackedBuffer();
  PackedBuffer(PackedBuffer&& other) noexcept;
  PackedBuffer& operator=(PackedBuffer&&) = delete;
  PackedBuffer(const PackedBuffer&) = delete;

  uint16_t* data() { return data_; }
  const uint16_t* data() const { return data_; }

 private:
  uint16_t* data_ = nullptr;
  size_t bytes_ = 0;  // mapped
};

// A BF16 weight [out, in] in kernels::pack_bf16_linear_weights' layout. Panels are packed in parallel on `pool` (null: the
// caller alone), each read with pread when the weight lies in a mapped file: the mapping's pages
// are not touched, so they never count as this process's resident memory. InputError naming the
// file when a read fails.
PackedBuffer pack_bf16_weight(const WeightRef& weight, ThreadPool* pool);

// Rows `ids` of a BF16 table [vocab, hidden], widened to f32 into y[count, hidden] (ids already
// range-checked); the same values kernels::embed gives from the table's f32 copy.
void gather_bf16_rows(const WeightRef& table, const int64_t* ids, int64_t count, float* y);

}  // namespace loopvla
