#include "runtime/io/utf8.h"

#include <cstdint>

namespace loopvla {

std::optional<size_t> first_invalid_utf8(std::string_view text) {
  const auto* s = reinterpret_cast<const uint8_t*>(text.data());
  const size_t n = text.size();
  size_t i = 0;
  while (i < n) {
    const uint8_t lead = s[i];
    if (lead < 0x80) { ++i; continue; }
    size_t length;
    uint32_t code;
    uint32_t minimum;
    if ((lead & 0xe0) == 0xc0) { length = 2; code = lead & 0x1fu; minimum = 0x80; }
    else if ((lead & 0xf0) == 0xe0) { length = 3; code = lead & 0x0fu; minimum = 0x800; }
    else if ((lead & 0xf8) == 0xf0) { length = 4; code = lead & 0x07u; minimum = 0x10000; }
    else return i;
    if (i + length > n) return i;
    for (size_t k = 1; k < length; ++k) {
      if ((s[i + k] & 0xc0) != 0x80) return i;
      code = (code << 6) | (s[i + k] & 0x3fu);
    }
    if (code < minimum || code > 0x10ffff || (code >= 0xd800 && code <= 0xdfff)) return i;
    i += length;
  }
  return std::nullopt;
}

}  // namespace loopvla
