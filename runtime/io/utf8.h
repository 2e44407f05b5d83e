// Strict UTF-8 validation (no overlong forms, no surrogates, nothing above U+10FFFF).
#pragma once

#include <cstddef>
#include <optional>
#include <string_view>

namespace loopvla {

// Offset of the first byte that starts an invalid sequence, or nullopt when all of `text` is valid.
std::optional<size_t> first_invalid_utf8(std::string_view text);

}  // namespace loopvla
