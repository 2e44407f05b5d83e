// Feeds arbitrary bytes to the .pt reader twice: as a whole file image (zip directory, records,
// pickle, views) and as a bare data.pkl (so the mutator reaches the unpickler without having to
// keep a zip CRC right). Any outcome but a result or an InputError (a crash, a sanitizer report,
// another exception) is a finding.
#include <cstddef>
#include <cstdint>

#include "importer/torch_archive.h"
#include "importer/torch_pickle.h"
#include "runtime/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(data), size);
  try {
    const auto archive = loopvla::parse_torch_archive(bytes, "fuzz.pt");
    // A file that parses must describe views inside the input.
    for (const auto& t : archive.tensors) {
      if (t.end < t.begin || t.end > size) __builtin_trap();
    }
  } catch (const loopvla::InputError&) {
  }
  try {
    const auto state = loopvla::parse_torch_pickle(bytes, "fuzz.pkl");
    for (const auto& t : state.tensors) {
      if (!t.storage.dtype || t.shape.size() != t.stride.size()) __builtin_trap();
    }
  } catch (const loopvla::InputError&) {
  }
  return 0;
}
