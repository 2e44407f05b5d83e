// Errors that reach the user. Bad input (a file, a flag, a tensor) throws InputError with a
// message that names what is wrong (the CLI exits 2). A broken internal invariant throws
// std::logic_error instead, which the CLI reports as an internal error (exit 70): a bug, never
// the user's input.
#pragma once

#include <stdexcept>
#include <string>

namespace loopvla {

class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace loopvla
