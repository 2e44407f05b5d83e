#include "interpreter/float_buffers.h"

namespace loopvla {

std::vector<float> FloatBuffers::take(size_t count, Contents contents) {
  if (count < kMinKeptFloats) return std::vector<float>(count, 0.0f);
  std::vector<float> buffer;
  // At most twice the size: lending a far larger buffer to a small value left the large value
  // that came next without one, so every run faulted in a fresh 6 MB MLP buffer until the kept set
  // had grown to fit (perf: 15 ms of a 40 ms 2B layer, for the first four runs).
  if (const auto it = kept_.lower_bound(count); it != kept_.end() && it->first <= 2 * count) {
    buffer = std::move(it->second);
    kept_.erase(it);
    if (contents == Contents::kZeros) {
      buffer.assign(count, 0.0f);  // within its capacity: no reallocation
    } else {
      buffer.resize(count);  // zeros only past its last size
    }
  } else {
    buffer.assign(count, 0.0f);
  }
  lent_.insert(buffer.data());
  return buffer;
}

void FloatBuffers::give(std::vector<float>&& buffer) {
  const auto it = lent_.find(buffer.data());
  if (it == lent_.end() || buffer.capacity() < kMinKeptFloats) {
    std::vector<float>().swap(buffer);
    return;
  }
  lent_.erase(it);
  const size_t capacity = buffer.capacity();
  kept_.emplace(capacity, std::move(buffer));
}

}  // namespace loopvla
