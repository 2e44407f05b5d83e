// What a threaded kernel call runs with: the thread pool and one scratch buffer, both owned by the
// caller and made once (the interpreter holds one; a generated runtime's policy_handle holds one,
// made at policy_open and sized there for its pool: runtime/policy_model.h). Kernels that take a
// context never allocate and never create threads; they split work by pure functions of the sizes
// (ThreadPool::parallel_for), so every output element is computed by one thread in a fixed order
// and the bits do not depend on the thread count.
//
// Sizing: scratch_floats must be at least the largest *_context_scratch_floats (runtime/kernels.h)
// of the calls made with the context, each asked with the pool's thread count.
#pragma once

#include <cstdint>

#include "runtime/thread_pool.h"

namespace loopvla::kernels {

struct ExecContext {
  ThreadPool* pool = nullptr;  // null: the caller's thread alone
  float* scratch = nullptr;    // scratch_floats floats, 64-byte aligned for best speed
  int64_t scratch_floats = 0;

  int threads() const { return pool == nullptr ? 1 : pool->size(); }
  // The same pool with the scratch past its first `used` floats (a kernel calling another).
  ExecContext after(int64_t used) const { return {pool, scratch + used, scratch_floats - used}; }
};

}  // namespace loopvla::kernels
