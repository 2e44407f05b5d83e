// Deterministic pseudo-random tensor values, streamed: SplitMix64(seed ^ FNV-1a(name)) uniform
// draws u in [-1, 1) mapped to center + half_width * u and written in the requested float dtype.
// Shared by synthetic checkpoints and seeded head initialization, so each tensor's values depend
// only on (seed, name) and are produced in small reused chunks (fresh pages are costly; a tensor
// of hundreds of MB never needs its own buffer).
#pragma once

#include <cstdint>
#include <string>

#include "runtime/dtype.h"
#include "runtime/io/byte_sink.h"

namespace loopvla {

struct ValueScale {
  float center = 0.0f;
  float half_width = 0.0f;  // 0: every value is `center`
};

void produce_seeded_values(const std::string& name, int64_t count, ValueScale scale, DType dtype, uint64_t seed,
                           const ByteSink& sink);

}  // namespace loopvla
