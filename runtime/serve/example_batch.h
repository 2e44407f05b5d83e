// The `examples` of an infer message, read into storage that is reused from request to request.
#pragma once

#include <cstddef>
#include <span>
#include <vector>

#include <msgpack.hpp>

#include "runtime/serve/serve_handler.h"

namespace loopvla::serve {

class ExampleBatch {
 public:
  // Reads message["examples"] (a list of {"image": [HxWx3 uint8 ndarray, ...], "lang": str}) and
  // checks it against `spec`. Throws InputError naming the field, e.g.
  // "examples[0].image[1] has dtype '<f4', the policy needs uint8 ('|u1')". The images point
  // into the message, so the batch is valid while the message's buffer is.
  void read(const msgpack::object& message, const ServeSpec& spec);
  std::span<const ServeExample> examples() const { return {pool_.data(), count_}; }

 private:
  std::vector<ServeExample> pool_;  // grows to the largest batch seen, never shrinks
  std::size_t count_ = 0;
};

}  // namespace loopvla::serve
