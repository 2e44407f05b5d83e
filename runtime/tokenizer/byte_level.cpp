#include "runtime/tokenizer/byte_level.h"

#include <array>

namespace loopvla::tokenizer {
namespace {

bool stands_for_itself(uint32_t b) {
  return (b >= '!' && b <= '~') || (b >= 0xa1 && b <= 0xac) || (b >= 0xae && b <= 0xff);
}

struct Alphabet {
  std::array<uint32_t, 256> code_point{};
  std::array<std::string, 256> utf8{};
  // Indexed by code point; the alphabet ends below U+0144. -1 = not in the alphabet.
  std::array<int16_t, 0x144> byte_of{};

  Alphabet() {
    byte_of.fill(-1);
    uint32_t next_extra = 0x100;
    for (uint32_t b = 0; b < 256; ++b) {
      const uint32_t cp = stands_for_itself(b) ? b : next_extra++;
      code_point[b] = cp;
      byte_of[cp] = static_cast<int16_t>(b);
      std::string& s = utf8[b];
      if (cp < 0x80) {
        s.push_back(static_cast<char>(cp));
      } else {
        s.push_back(static_cast<char>(0xc0 | (cp >> 6)));
        s.push_back(static_cast<char>(0x80 | (cp & 0x3f)));
      }
    }
  }
};

const Alphabet& alphabet() {
  static const Alphabet table;
  return table;
}

}  // namespace

uint32_t byte_to_code_point(uint8_t byte) { return alphabet().code_point[byte]; }

std::optional<uint8_t> code_point_to_byte(uint32_t cp) {
  if (cp >= alphabet().byte_of.size() || alphabet().byte_of[cp] < 0) return std::nullopt;
  return static_cast<uint8_t>(alphabet().byte_of[cp]);
}

std::string bytes_to_byte_level(std::string_view bytes) {
  const Alphabet& a = alphabet();
  std::string out;
  out.reserve(bytes.size() * 2);
  for (const char c : bytes) out += a.utf8[static_cast<uint8_t>(c)];
  return out;
}

std::optional<std::string> byte_level_to_bytes(std::string_view token) {
  std::string out;
  out.reserve(token.size());
  size_t i = 0;
  while (i < token.size()) {
    const auto lead = static_cast<uint8_t>(token[i]);
    uint32_t cp;
    if (lead < 0x80) {
      cp = lead;
      i += 1;
    } else if ((lead & 0xe0) == 0xc0 && i + 1 < token.size() &&
               (static_cast<uint8_t>(token[i + 1]) & 0xc0) == 0x80) {
      cp = ((lead & 0x1fu) << 6) | (static_cast<uint8_t>(token[i + 1]) & 0x3fu);
      i += 2;
    } else {
      return std::nullopt;  // three- and four-byte characters are never in the alphabet
    }
    const auto byte = code_point_to_byte(cp);
    if (!byte) return std::nullopt;
    out.push_back(static_cast<char>(*byte));
  }
  return out;
}

}  // namespace loopvla::tokenizer
