#include "runtime/thread_pool.h"

#include <sched.h>

#include <string>
#include <system_error>
#include <type_traits>

#include "runtime/error.h"

namespace loopvla {
namespace {
// Spinning before sleeping on the futex: long enough to catch back-to-back kernels of a layer,
// short enough not to matter when the machine is oversubscribed (a pause is 10-140 cycles depending
// on the core, so this is roughly 10-100 us).
constexpr int kSpinIterations = 2000;

inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#else
  std::this_thread::yield();
#endif
}
}  // namespace

// The CPUs this process may run on (its affinity mask, which a cpuset or taskset narrows), not
// every core of the machine: more threads than that would only wait for each other.
int ThreadPool::default_threads() {
  cpu_set_t allowed;
  if (sched_getaffinity(0, sizeof allowed, &allowed) == 0 && CPU_COUNT(&allowed) > 0) return CPU_COUNT(&allowed);
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : static_cast<int>(n);
}

ThreadPool::ThreadPool(int threads) : threads_(threads < 1 ? 1 : threads) {
  if (threads_ > kMaxThreads) throw InputError("--threads " + std::to_string(threads_) + " is above " + std::to_string(kMaxThreads));
  workers_.reserve(static_cast<size_t>(threads_ - 1));
  try {
    for (int t = 1; t < threads_; ++t) workers_.emplace_back([this, t] { worker(t); });
  } catch (const std::system_error& e) {  // the system would not start them all
    stop_workers();
    throw InputError("cannot start " + std::to_string(threads_) + " threads: " + e.what());
  }
}

ThreadPool::~ThreadPool() { stop_workers(); }

void ThreadPool::stop_workers() {
  stop_ = true;
  generation_.fetch_add(1, std::memory_order_release);
  generation_.notify_all();
  for (auto& w : workers_) w.join();
  workers_.clear();
}

void ThreadPool::run_chunk(int t) const {
  const int64_t begin = chunk_begin(count_, t, threads_), end = chunk_begin(count_, t + 1, threads_);
  if (begin < end) fn_(ctx_, begin, end, t);
}

void ThreadPool::run(int64_t count, Trampoline fn, const void* ctx) {
  fn_ = fn;
  ctx_ = ctx;
  count_ = count;
  if (threads_ == 1) return run_chunk(0);
  pending_.store(threads_ - 1, std::memory_order_relaxed);
  generation_.fetch_add(1, std::memory_order_release);  // publishes fn_, ctx_, count_
  generation_.notify_all();
  run_chunk(0);
  for (int spin = 0;; ++spin) {
    const int left = pending_.load(std::memory_order_acquire);
    if (left == 0) break;
    if (spin < kSpinIterations) {
      cpu_relax();
    } else {
      pending_.wait(left, std::memory_order_acquire);
    }
  }
}

void ThreadPool::worker(int t) {
  uint64_t seen = 0;
  for (;;) {
    uint64_t now = generation_.load(std::memory_order_acquire);
    for (int spin = 0; now == seen; ++spin) {
      if (spin < kSpinIterations) {
        cpu_relax();
      } else {
        generation_.wait(seen, std::memory_order_acquire);
      }
      now = generation_.load(std::memory_order_acquire);
    }
    seen = now;
    if (stop_) return;
    run_chunk(t);
    if (pending_.fetch_sub(1, std::memory_order_acq_rel) == 1) pending_.notify_one();
  }
}

}  // namespace loopvla
