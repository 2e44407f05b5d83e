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

namespace {

// Length of the valid sequence starting at s[0] (1..4), or minus the length of its maximal
// invalid subpart (-1..-3): the lead and the continuation bytes that were still acceptable.
int utf8_sequence(const uint8_t* s, size_t available) {
  const uint8_t lead = s[0];
  if (lead < 0x80) return 1;
  int length;
  uint8_t low = 0x80, high = 0xbf;  // the range allowed for the first continuation byte
  if (lead >= 0xc2 && lead <= 0xdf) length = 2;
  else if (lead >= 0xe0 && lead <= 0xef) {
    length = 3;
    if (lead == 0xe0) low = 0xa0;   // no overlong forms
    if (lead == 0xed) high = 0x9f;  // no surrogates
  } else if (lead >= 0xf0 && lead <= 0xf4) {
    length = 4;
    if (lead == 0xf0) low = 0x90;
    if (lead == 0xf4) high = 0x8f;  // nothing above U+10FFFF
  } else {
    return -1;
  }
  for (int k = 1; k < length; ++k) {
    if (static_cast<size_t>(k) >= available) return -k;
    const uint8_t c = s[k];
    const bool ok = k == 1 ? (c >= low && c <= high) : (c >= 0x80 && c <= 0xbf);
    if (!ok) return -k;
  }
  return length;
}

}  // namespace

std::string utf8_lossy(std::string_view bytes) {
  const auto* s = reinterpret_cast<const uint8_t*>(bytes.data());
  std::string out;
  out.reserve(bytes.size());
  size_t i = 0;
  while (i < bytes.size()) {
    const int n = utf8_sequence(s + i, bytes.size() - i);
    if (n > 0) {
      out.append(bytes.substr(i, static_cast<size_t>(n)));
      i += static_cast<size_t>(n);
    } else {
      out += "\xEF\xBF\xBD";  // U+FFFD
      i += static_cast<size_t>(-n);
    }
  }
  return out;
}

}  // namespace loopvla
