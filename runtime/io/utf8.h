// Strict UTF-8 validation (no overlong forms, no surrogates, nothing above U+10FFFF).
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

namespace loopvla {

// Offset of the first byte that starts an invalid sequence, or nullopt when all of `text` is valid.
std::optional<size_t> first_invalid_utf8(std::string_view text);

// `bytes` as valid UTF-8: each maximal invalid subsequence (Unicode's "maximal subpart", what
// Rust's String::from_utf8_lossy and Python's errors="replace" use) becomes one U+FFFD.
std::string utf8_lossy(std::string_view bytes);

}  // namespace loopvla
