#include "runtime/tokenizer/tokenizer.h"

#include <cstdlib>
#include <memory>

#include <utf8proc.h>

#include "runtime/error.h"
#include "runtime/io/utf8.h"
#include "runtime/tokenizer/byte_level.h"

namespace loopvla::tokenizer {
namespace {

bool is_ascii(std::string_view text) {
  for (const char c : text) {
    if (static_cast<unsigned char>(c) >= 0x80) return false;
  }
  return true;
}

// NFC of valid UTF-8 (ASCII is its own NFC, the common case, and skips the library).
std::string nfc(std::string_view text) {
  if (is_ascii(text)) return std::string(text);
  utf8proc_uint8_t* mapped = nullptr;
  const utf8proc_ssize_t n = utf8proc_map(reinterpret_cast<const utf8proc_uint8_t*>(text.data()),
                                          static_cast<utf8proc_ssize_t>(text.size()), &mapped,
                                          static_cast<utf8proc_option_t>(UTF8PROC_STABLE | UTF8PROC_COMPOSE));
  std::unique_ptr<utf8proc_uint8_t, decltype(&std::free)> owned(mapped, &std::free);
  if (n < 0) throw InputError(std::string("tokenizer: NFC normalization failed (") + utf8proc_errmsg(n) + ")");
  return std::string(reinterpret_cast<const char*>(mapped), static_cast<size_t>(n));
}

}  // namespace

std::optional<std::pair<size_t, size_t>> Tokenizer::next_added_token(std::string_view text, size_t from) const {
  for (size_t pos = from; pos < text.size(); ++pos) {
    const auto& candidates = added_by_first_byte_[static_cast<uint8_t>(text[pos])];
    std::optional<size_t> best;
    for (const uint32_t index : candidates) {
      const std::string& content = added_[index].content;
      if (text.compare(pos, content.size(), content) != 0) continue;
      if (!best || content.size() > added_[*best].content.size()) best = index;
    }
    if (best) return std::make_pair(pos, *best);
  }
  return std::nullopt;
}

void Tokenizer::encode_stretch(std::string_view text, std::vector<int32_t>& out) const {
  if (text.empty()) return;
  const std::string normalized = nfc_ ? nfc(text) : std::string(text);
  std::vector<std::string_view> pieces;
  if (split_) split_->split(normalized, pieces);
  else pieces.push_back(normalized);
  for (const std::string_view piece : pieces) bpe_.encode_piece(piece, out);
}

std::vector<int32_t> Tokenizer::encode(std::string_view text) const {
  if (const auto bad = first_invalid_utf8(text)) {
    throw InputError("tokenizer: the text is not valid UTF-8 (byte " + std::to_string(*bad) + ")");
  }
  std::vector<int32_t> ids;
  ids.reserve(text.size() / 3 + 4);
  size_t from = 0;
  while (from < text.size()) {
    const auto added = next_added_token(text, from);
    const size_t stretch_end = added ? added->first : text.size();
    encode_stretch(text.substr(from, stretch_end - from), ids);
    if (!added) break;
    ids.push_back(added_[added->second].id);
    from = stretch_end + added_[added->second].content.size();
  }
  return ids;
}

std::string Tokenizer::decode(std::span<const int32_t> ids, bool skip_special_tokens) const {
  std::string bytes;
  for (const int32_t id : ids) {
    const std::string& token = id_to_token(id);
    if (skip_special_tokens && is_added_[id] == 2) continue;
    // Hugging Face's byte-level decoder keeps a token's own bytes when one of its characters is
    // outside the byte alphabet (added tokens such as "<|im_start|>" are inside it anyway).
    if (auto raw = byte_level_to_bytes(token)) bytes += *raw;
    else bytes += token;
  }
  return utf8_lossy(bytes);
}

std::optional<int32_t> Tokenizer::token_to_id(std::string_view token) const {
  for (const AddedToken& a : added_) {
    if (a.content == token) return a.id;
  }
  const int32_t id = bpe_.vocab().find(token);
  if (id < 0) return std::nullopt;
  return id;
}

const std::string& Tokenizer::id_to_token(int32_t id) const {
  if (id < 0 || static_cast<size_t>(id) >= tokens_.size() || (tokens_[id].empty())) {
    throw InputError("tokenizer: id " + std::to_string(id) + " has no token (ids run 0.." +
                     std::to_string(tokens_.size() - 1) + ")");
  }
  return tokens_[id];
}

}  // namespace loopvla::tokenizer
