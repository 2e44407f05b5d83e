// A receiver of bytes in order, in chunks of any size: how streamed tensors (checkpoint copies,
// seeded initializations) reach a writer without ever sitting in memory whole.
#pragma once

#include <cstddef>
#include <functional>
#include <span>

namespace loopvla {

using ByteSink = std::function<void(std::span<const std::byte>)>;
// Emits a tensor's bytes into a sink; must emit exactly the tensor's byte size.
using BytesProducer = std::function<void(const ByteSink&)>;

}  // namespace loopvla
