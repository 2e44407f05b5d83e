#include "importer/seeded_values.h"

#include <algorithm>
#include <cstring>
#include <vector>

#include "runtime/random.h"

namespace loopvla {

void produce_seeded_values(const std::string& name, int64_t count, ValueScale scale, DType dtype, uint64_t seed,
                           const ByteSink& sink) {
  SplitMix64 rng(seed ^ stable_hash(name));
  // 16 Ki values (64 KB in f32): below malloc's mmap threshold, so the chunk reuses heap pages
  // instead of faulting in fresh ones for every tensor.
  constexpr int64_t kChunk = int64_t{1} << 14;
  const size_t width = dtype_size(dtype);
  std::vector<std::byte> buffer(static_cast<size_t>(std::min(count, kChunk)) * width);
  for (int64_t remaining = count; remaining > 0;) {
    const int64_t n = std::min(remaining, kChunk);
    for (int64_t i = 0; i < n; ++i) {
      const float v = scale.center + scale.half_width * rng.uniform_pm1();
      std::byte* dst = buffer.data() + static_cast<size_t>(i) * width;
      if (dtype == DType::kF32) {
        std::memcpy(dst, &v, 4);
      } else {
        const uint16_t bits = dtype == DType::kBF16 ? f32_to_bf16(v) : f32_to_f16(v);
        std::memcpy(dst, &bits, 2);
      }
    }
    sink(std::span<const std::byte>(buffer.data(), static_cast<size_t>(n) * width));
    remaining -= n;
  }
}

}  // namespace loopvla
