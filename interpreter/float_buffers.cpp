#include "interpreter/float_buffers.h"

namespace loopvla {

std::vector<float> FloatBuffers::take(size_t count, Contents contents) {
  if (count < kMinKeptFloats) return std::vector<float>(count, 0.0f);
  std::vector<float> buffer;
  if (const auto it = kept_.lower_bound(count); it != kept_.end()) {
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
