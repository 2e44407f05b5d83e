// Text to token ids and back, identical to Hugging Face `tokenizers` on byte-level BPE tokenizers
// such as Qwen's (tokenizer.json). Encoding: added tokens are cut out of the raw text first
// (literal, case-sensitive, leftmost-longest); each stretch between them is NFC-normalized, split
// by the pre-tokenizer regex, byte-level mapped and merged by BPE rank. No BOS/EOS is added.
// Decoding: byte-level strings back to bytes, each maximal invalid UTF-8 subsequence becoming one
// U+FFFD. The runtime side: knows nothing of the IR.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "runtime/tokenizer/bpe.h"
#include "runtime/tokenizer/split_regex.h"

namespace loopvla::tokenizer {

struct AddedToken {
  int32_t id;
  std::string content;
  bool special;  // only decode(skip_special_tokens) looks at it
};

class Tokenizer {
 public:
  // Parses tokenizer.json text; `origin` names it in errors. Throws InputError for truncated or
  // malformed JSON, merges of unknown tokens, duplicate ids, and any model, normalizer,
  // pre-tokenizer or decoder this implementation does not reproduce exactly.
  static Tokenizer from_json(std::string_view json, const std::string& origin);
  // Reads PATH/tokenizer.json (PATH a directory: a tokenizer fixture or a Hugging Face model
  // directory) or PATH itself when it is a file. tokenizer_config.json, when present beside it,
  // must be valid JSON that asks for no BOS token (Qwen's does not).
  static Tokenizer load(const std::filesystem::path& path);

  // Throws InputError when `text` is not valid UTF-8 (naming the byte offset).
  std::vector<int32_t> encode(std::string_view text) const;
  // Throws InputError for an id with no token.
  std::string decode(std::span<const int32_t> ids, bool skip_special_tokens = false) const;

  std::optional<int32_t> token_to_id(std::string_view token) const;
  // The vocabulary string of `id` (byte-level spelled for BPE tokens); throws for an unknown id.
  const std::string& id_to_token(int32_t id) const;
  // One past the largest id (151,669 for Qwen; the models pad their embeddings beyond it).
  size_t vocab_size() const { return tokens_.size(); }
  const std::vector<AddedToken>& added_tokens() const { return added_; }

 private:
  Tokenizer(BpeModel bpe, std::optional<SplitRegex> split) : bpe_(std::move(bpe)), split_(std::move(split)) {}
  friend class TokenizerLoader;

  void encode_stretch(std::string_view text, std::vector<int32_t>& out) const;
  // The leftmost-longest added token starting at or after `from`: {position, index into added_}.
  std::optional<std::pair<size_t, size_t>> next_added_token(std::string_view text, size_t from) const;

  BpeModel bpe_;
  std::optional<SplitRegex> split_;
  bool nfc_ = false;
  std::vector<AddedToken> added_;
  std::vector<std::string> tokens_;  // by id; empty where no token has the id
  std::vector<uint8_t> is_added_;    // by id: 0 BPE token, 1 added, 2 added and special
  std::vector<uint32_t> added_by_first_byte_[256];  // indices into added_, by first byte
};

}  // namespace loopvla::tokenizer
