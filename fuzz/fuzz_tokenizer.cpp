// Feeds arbitrary bytes to the tokenizer: as a tokenizer.json for the loader and, once a small
// tokenizer is loaded, as text for the encoder. Any outcome but a result or an InputError (a
// crash, a sanitizer report, another exception) is a finding, and so is a text that encodes but
// does not decode back to itself when it is ASCII (ASCII is its own NFC).
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "runtime/error.h"
#include "runtime/tokenizer/tokenizer.h"

namespace {

// A byte-level BPE tokenizer.json small enough to load on every input: the 256 byte tokens (the
// printable ASCII ones spelled as themselves), two merges, two added tokens.
std::string small_tokenizer_json() {
  std::string vocab;
  int extra = 0;
  for (int b = 0; b < 256; ++b) {
    const bool itself = (b >= '!' && b <= '~') || (b >= 0xa1 && b <= 0xac) || (b >= 0xae && b <= 0xff);
    const int cp = itself ? b : 256 + extra++;
    char entry[32];
    std::snprintf(entry, sizeof(entry), "\"\\u%04x\": %d, ", cp, b);
    vocab += entry;
  }
  vocab += R"("ab": 256, "\u0120a": 257)";
  return R"({"added_tokens": [{"id": 258, "content": "<|x|>", "special": true}, {"id": 259, "content": "<|xy|>"}],
  "normalizer": {"type": "NFC"},
  "pre_tokenizer": {"type": "Sequence", "pretokenizers": [
    {"type": "Split", "pattern": {"Regex": "(?i:'s|'t)|[^\\r\\n\\p{L}\\p{N}]?\\p{L}+|\\p{N}| ?[^\\s\\p{L}\\p{N}]+[\\r\\n]*|\\s*[\\r\\n]+|\\s+(?!\\S)|\\s+"}, "behavior": "Isolated", "invert": false},
    {"type": "ByteLevel", "add_prefix_space": false, "use_regex": false}]},
  "decoder": {"type": "ByteLevel"},
  "model": {"type": "BPE", "vocab": {)" + vocab + R"(}, "merges": [["a", "b"], "\u0120 a"]}})";
}

const loopvla::tokenizer::Tokenizer& small_tokenizer() {
  static const loopvla::tokenizer::Tokenizer t = loopvla::tokenizer::Tokenizer::from_json(small_tokenizer_json(), "fuzz-small");
  return t;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
    const auto t = loopvla::tokenizer::Tokenizer::from_json(bytes, "fuzz");
    (void)t.encode("pick up the bowl");
  } catch (const loopvla::InputError&) {
  }
  try {
    const auto ids = small_tokenizer().encode(bytes);
    const std::string back = small_tokenizer().decode(ids);
    bool ascii = true;
    for (const char c : bytes) ascii = ascii && static_cast<unsigned char>(c) < 0x80;
    if (ascii && back != bytes) __builtin_trap();
  } catch (const loopvla::InputError&) {
  }
  return 0;
}
