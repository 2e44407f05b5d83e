// Errors that reach the user. Bad input (a file, a flag, a tensor) throws InputError with a
// message that names what is wrong; internal invariants use assert instead.
#pragma once

#include <stdexcept>
#include <string>

namespace loopvla {

class InputError : public std::runtime_error {
 public:
  explicit InputError(const std::string& message) : std::runtime_error(message) {}
};

}  // namespace loopvla
