// The float buffers an interpreter's runs hold their values in, reused from one value to the next
// and from one run to the next. A fresh std::vector per value cost a quarter of a 2B decoder
// layer's time at S = 256: buffers that large come from mmap, so every value paid page faults and
// the kernel's zeroing again. Runs are serialized (Interpreter::run holds the pool lock), so the
// buffers need no lock of their own.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <unordered_set>
#include <vector>

namespace loopvla {

class FloatBuffers {
 public:
  // `count` floats in a kept buffer with room when there is one (the smallest, and at most twice
  // the size), else a new one:
  // zeros, or (kStale, for a caller that writes every element) whatever the buffer last held,
  // which spares a pass of stores over memory the kernel is about to write anyway.
  enum class Contents : uint8_t { kZeros, kStale };
  std::vector<float> take(size_t count, Contents contents = Contents::kZeros);
  // Takes a buffer back when it is one `take` lent (the same storage: moved, never copied or
  // regrown); anything else is freed. Small buffers are never kept: malloc serves them well.
  void give(std::vector<float>&& buffer);

 private:
  static constexpr size_t kMinKeptFloats = size_t{1} << 14;  // 64 KiB
  std::multimap<size_t, std::vector<float>> kept_;            // by capacity
  std::unordered_set<const float*> lent_;
};

}  // namespace loopvla
