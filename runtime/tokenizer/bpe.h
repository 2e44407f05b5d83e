// The BPE model of a byte-level tokenizer: the vocabulary, the merges by rank, and the merge loop
// that turns one pre-tokenized piece into ids. It knows nothing of added tokens, normalization or
// the split regex (tokenizer.h puts those in front of it).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "runtime/tokenizer/flat_tables.h"

namespace loopvla::tokenizer {

// Hashes std::string keys and finds them by std::string_view without building a string.
struct StringHash {
  using is_transparent = void;
  size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
};

class BpeModel {
 public:
  // `vocab` maps vocabulary strings to ids. Throws InputError naming `origin` when a byte of the
  // byte-level alphabet has no token.
  BpeModel(TokenTable vocab, const std::string& origin);
  // Hugging Face's ignore_merges: a piece that is a whole vocabulary entry is that one token.
  void set_ignore_merges(bool ignore) { ignore_merges_ = ignore; }

  // Adds the merge of `left` and `right` at the next rank; throws InputError (naming the merge by
  // `index`) when either side or their join is not in the vocabulary. A pair listed twice keeps
  // its last rank, as Hugging Face's loader does.
  void add_merge(std::string_view left, std::string_view right, size_t index, const std::string& origin);

  // The ids of one piece (raw UTF-8 bytes, not yet byte-level mapped). Results of short pieces are
  // cached; thread-safe.
  void encode_piece(std::string_view piece, std::vector<int32_t>& out) const;

  const TokenTable& vocab() const { return vocab_; }
  size_t heap_bytes() const { return vocab_.heap_bytes() + merges_.heap_bytes(); }
  size_t merge_count() const { return merges_.size(); }

 private:
  std::vector<int32_t> merge_piece(std::string_view piece) const;

  TokenTable vocab_;
  int32_t byte_token_[256];
  bool ignore_merges_ = false;
  MergeTable merges_;
  std::string joined_;  // scratch of add_merge

  // Pieces repeat (" the", " robot"): their ids are kept, up to a bound so memory stays flat.
  struct Cache {
    std::mutex mutex;
    std::unordered_map<std::string, std::vector<int32_t>, StringHash, std::equal_to<>> ids;
  };
  std::unique_ptr<Cache> cache_ = std::make_unique<Cache>();
};

}  // namespace loopvla::tokenizer
