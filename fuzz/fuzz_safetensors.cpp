// Feeds arbitrary bytes to the safetensors header parser as a whole file image. Any outcome but
// a parsed header or an InputError (a crash, a sanitizer report, another exception) is a finding.
#include <cstddef>
#include <cstdint>

#include "runtime/io/safetensors.h"
#include "runtime/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const auto header = loopvla::parse_safetensors(
        std::span<const std::byte>(reinterpret_cast<const std::byte*>(data), size), "fuzz");
    // A header that parses must describe a buffer inside the input.
    for (const auto& t : header.tensors) {
      if (header.data_start + t.end > size) __builtin_trap();
    }
  } catch (const loopvla::InputError&) {
  }
  return 0;
}
