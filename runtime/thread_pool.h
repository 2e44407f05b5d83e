// A small persistent thread pool for deterministic data-parallel kernels (from the GEMM prototype).
//
// Created once (at policy open or interpreter load: the workers live as long as the pool); a job
// never allocates or creates threads. parallel_for splits [0, count) into size() contiguous
// chunks by a fixed formula, chunk t always going to thread t (thread 0 is the caller), so which
// indices a thread handles depends only on count and size(), never on timing. Kernels that give
// each output element to exactly one index therefore produce the same bits whatever the thread
// count.
//
// Waiting: workers spin briefly on the job counter (a job usually follows another within
// microseconds inside a forward pass), then sleep in std::atomic::wait (a futex on Linux), so an
// idle pool costs nothing and an oversubscribed machine is not starved by spinners.
#pragma once

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

namespace loopvla {

class ThreadPool {
 public:
  explicit ThreadPool(int threads);  // threads < 1 counts as 1; threads - 1 workers are started
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int size() const { return threads_; }

  // The online cores (std::thread::hardware_concurrency, at least 1): the default thread count.
  static int default_threads();
  // More threads than this is a mistake in a flag, not a machine (InputError at construction).
  static constexpr int kMaxThreads = 1024;

  // The chunk of [0, count) that thread t of `threads` runs: [count*t/threads, count*(t+1)/threads).
  static int64_t chunk_begin(int64_t count, int t, int threads) { return count * t / threads; }

  // Runs fn(begin, end, thread) for each thread's non-empty chunk and returns when all are done.
  // fn must not throw. One job at a time: not reentrant, not callable from several threads at once.
  template <class Fn>
  void parallel_for(int64_t count, Fn&& fn) {
    auto call = [](const void* ctx, int64_t begin, int64_t end, int t) { (*static_cast<const std::remove_reference_t<Fn>*>(ctx))(begin, end, t); };
    run(count, call, &fn);
  }

 private:
  using Trampoline = void (*)(const void* ctx, int64_t begin, int64_t end, int t);
  void run(int64_t count, Trampoline fn, const void* ctx);
  void worker(int t);
  void stop_workers();
  void run_chunk(int t) const;

  int threads_;
  std::vector<std::thread> workers_;
  // The current job, published by the release increment of generation_.
  Trampoline fn_ = nullptr;
  const void* ctx_ = nullptr;
  int64_t count_ = 0;
  bool stop_ = false;
  alignas(64) std::atomic<uint64_t> generation_{0};  // bumped once per job
  alignas(64) std::atomic<int> pending_{0};          // workers still running the current job
};

// parallel_for on `pool`, or fn(0, count, 0) on the caller when there is none (one thread).
template <class Fn>
void parallel_for(ThreadPool* pool, int64_t count, Fn&& fn) {
  if (pool == nullptr || pool->size() == 1) {
    if (count > 0) fn(int64_t{0}, count, 0);
    return;
  }
  pool->parallel_for(count, fn);
}

}  // namespace loopvla
