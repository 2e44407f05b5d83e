// The runtime sources a generated project compiles (kernels, halting, packed weights, the policy
// program and its file I/O), embedded in the loopvla binary at build time.
#pragma once

#include <string_view>
#include <vector>

namespace loopvla::codegen {

struct EmbeddedFile {
  std::string_view path;  // relative to the project root, e.g. "runtime/kernels.h"
  std::string_view contents;
};

const std::vector<EmbeddedFile>& embedded_runtime_files();

}  // namespace loopvla::codegen
