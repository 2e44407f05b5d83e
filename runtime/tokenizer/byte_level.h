// GPT-2's byte-level alphabet (`bytes_to_unicode`): every byte 0-255 stands for one printable code
// point, so a BPE over strings of these code points covers any byte sequence without an unknown
// token. Printable Latin-1 bytes stand for themselves; the other 68 bytes map, in byte order, to
// U+0100 onwards (space 0x20 -> U+0120 'Ġ', newline 0x0A -> U+010A 'Ċ').
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace loopvla::tokenizer {

// The code point that stands for `byte`.
uint32_t byte_to_code_point(uint8_t byte);
// The byte a code point stands for, or nullopt when it is not in the alphabet.
std::optional<uint8_t> code_point_to_byte(uint32_t cp);

// `bytes` spelled in the alphabet, UTF-8 encoded (what tokenizer.json's vocabulary holds).
std::string bytes_to_byte_level(std::string_view bytes);
// The bytes a vocabulary string stands for, or nullopt when one of its characters is not in the
// alphabet (the byte-level decoder then keeps the string's own bytes, as Hugging Face does).
std::optional<std::string> byte_level_to_bytes(std::string_view token);

}  // namespace loopvla::tokenizer
