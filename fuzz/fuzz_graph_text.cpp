// Feeds arbitrary text to the IR parser and verifier, as a model file's loopvla.graph metadata
// (untrusted input) would. Any outcome but a verified graph or an InputError is a finding.
#include <cstddef>
#include <cstdint>
#include <string>

#include "graph/text_format.h"
#include "graph/verifier.h"
#include "runtime/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const float kWeight[16] = {};
  const std::string text(reinterpret_cast<const char*>(data), size);
  loopvla::Graph g;
  g.add_weight("w", loopvla::WeightRef{loopvla::DType::kF32, {4, 4}, std::as_bytes(std::span(kWeight)), nullptr});
  try {
    loopvla::parse_graph(text, g);
    loopvla::verify_graph(g);
    (void)loopvla::print_graph(g);
  } catch (const loopvla::InputError&) {
  }
  return 0;
}
