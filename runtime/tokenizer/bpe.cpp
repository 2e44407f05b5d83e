#include "runtime/tokenizer/bpe.h"

#include <queue>

#include "runtime/error.h"
#include "runtime/tokenizer/byte_level.h"

namespace loopvla::tokenizer {
namespace {

// Hugging Face's BPE caches 10,000 words; the same bound keeps a long-running policy's heap flat.
constexpr size_t kCacheEntries = 10000;
// Longer pieces are rare and not worth keeping.
constexpr size_t kCacheMaxPieceBytes = 64;

std::string quoted(std::string_view s) { return "'" + std::string(s) + "'"; }

}  // namespace

BpeModel::BpeModel(TokenTable vocab, const std::string& origin) : vocab_(std::move(vocab)) {
  for (int b = 0; b < 256; ++b) {
    const std::string symbol = bytes_to_byte_level(std::string(1, static_cast<char>(b)));
    const int32_t id = vocab_.find(symbol);
    if (id < 0) {
      throw InputError(origin + ": model.vocab has no token for byte " + std::to_string(b) + " (" +
                       quoted(symbol) + "); a byte-level BPE needs all 256");
    }
    byte_token_[b] = id;
  }
  merges_.reserve(vocab_.size());
}

void BpeModel::add_merge(std::string_view left, std::string_view right, size_t index, const std::string& origin) {
  auto id_of = [&](std::string_view token, const char* role) {
    const int32_t id = vocab_.find(token);
    if (id < 0) {
      throw InputError(origin + ": model.merges[" + std::to_string(index) + "] (" + quoted(left) + " " +
                       quoted(right) + ") " + role + " " + quoted(token) + " is not in model.vocab");
    }
    return id;
  };
  const int32_t a = id_of(left, "merges the unknown token");
  const int32_t b = id_of(right, "merges the unknown token");
  joined_.assign(left).append(right);
  const int32_t result = id_of(joined_, "makes the token");
  merges_.set(a, b, Merge{static_cast<int32_t>(index), result});
}

std::vector<int32_t> BpeModel::merge_piece(std::string_view piece) const {
  if (ignore_merges_) {
    const int32_t whole = vocab_.find(bytes_to_byte_level(piece));
    if (whole >= 0) return {whole};
  }
  // One symbol per byte, linked so a merge removes its right side in O(1).
  struct Symbol {
    int32_t id;
    int32_t prev;
    int32_t next;
  };
  const auto n = static_cast<int32_t>(piece.size());
  std::vector<Symbol> symbols(piece.size());
  for (int32_t i = 0; i < n; ++i) {
    symbols[i] = Symbol{byte_token_[static_cast<uint8_t>(piece[i])], i - 1, i + 1 < n ? i + 1 : -1};
  }
  // Candidate merges, lowest rank first and leftmost among equals (Hugging Face's order). An entry
  // goes stale when a neighbour merges first; it is then skipped on pop.
  struct Candidate {
    int32_t rank;
    int32_t left;  // index of the left symbol
    int32_t left_id;
    int32_t right_id;
    bool operator>(const Candidate& o) const { return rank != o.rank ? rank > o.rank : left > o.left; }
  };
  std::priority_queue<Candidate, std::vector<Candidate>, std::greater<>> queue;
  auto consider = [&](int32_t left) {
    if (left < 0 || symbols[left].next < 0) return;
    const int32_t right_id = symbols[symbols[left].next].id;
    if (const Merge* m = merges_.find(symbols[left].id, right_id)) {
      queue.push(Candidate{m->rank, left, symbols[left].id, right_id});
    }
  };
  for (int32_t i = 0; i + 1 < n; ++i) consider(i);
  while (!queue.empty()) {
    const Candidate c = queue.top();
    queue.pop();
    Symbol& left = symbols[c.left];
    if (left.id != c.left_id || left.next < 0 || symbols[left.next].id != c.right_id) continue;
    const Merge* m = merges_.find(c.left_id, c.right_id);
    const int32_t right = left.next;
    left.id = m->result;
    left.next = symbols[right].next;
    if (left.next >= 0) symbols[left.next].prev = c.left;
    symbols[right].id = -1;  // dead: never matches a candidate again
    consider(left.prev);
    consider(c.left);
  }
  std::vector<int32_t> ids;
  for (int32_t i = n > 0 ? 0 : -1; i >= 0; i = symbols[i].next) ids.push_back(symbols[i].id);
  return ids;
}

void BpeModel::encode_piece(std::string_view piece, std::vector<int32_t>& out) const {
  const bool cacheable = piece.size() <= kCacheMaxPieceBytes;
  if (cacheable) {
    std::lock_guard<std::mutex> lock(cache_->mutex);
    const auto it = cache_->ids.find(piece);
    if (it != cache_->ids.end()) {
      out.insert(out.end(), it->second.begin(), it->second.end());
      return;
    }
  }
  std::vector<int32_t> ids = merge_piece(piece);
  out.insert(out.end(), ids.begin(), ids.end());
  if (cacheable) {
    std::lock_guard<std::mutex> lock(cache_->mutex);
    if (cache_->ids.size() < kCacheEntries) cache_->ids.emplace(std::string(piece), std::move(ids));
  }
}

}  // namespace loopvla::tokenizer
