#include "runtime/tokenizer/flat_tables.h"

#include <functional>

namespace loopvla::tokenizer {
namespace {

uint32_t hash_of(std::string_view s) { return static_cast<uint32_t>(std::hash<std::string_view>{}(s)); }

// A 64-bit mix (splitmix64's finalizer): neighbouring id pairs land far apart.
uint64_t mix(uint64_t x) {
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

uint64_t pair_key(int32_t left, int32_t right) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(left)) << 32) | static_cast<uint32_t>(right);
}

// Slots stay at most 5/8 full: short probe runs at a moderate heap.
constexpr bool too_full(size_t entries, size_t slots) { return 8 * entries > 5 * slots; }

size_t slots_for(size_t entries) {
  size_t n = 16;
  while (too_full(entries, n)) n *= 2;
  return n;
}

}  // namespace

void TokenTable::reserve(size_t entries) {
  ids_.reserve(entries);
  starts_.reserve(entries + 1);
  arena_.reserve(entries * 8);
  if (slots_.size() < slots_for(entries)) rehash(slots_for(entries));
}

size_t TokenTable::slot_of(std::string_view token, uint32_t hash) const {
  const size_t mask = slots_.size() - 1;
  for (size_t i = hash & mask;; i = (i + 1) & mask) {
    const Slot& s = slots_[i];
    if (s.entry < 0 || (s.hash == hash && this->token(static_cast<size_t>(s.entry)) == token)) return i;
  }
}

void TokenTable::rehash(size_t slot_count) {
  slots_.assign(slot_count, Slot{0, -1});
  for (size_t e = 0; e < ids_.size(); ++e) {
    const uint32_t h = hash_of(token(e));
    slots_[slot_of(token(e), h)] = Slot{h, static_cast<int32_t>(e)};
  }
}

bool TokenTable::insert(std::string_view token, int32_t id) {
  if (too_full(ids_.size() + 1, slots_.size())) rehash(slots_for(ids_.size() + 1));
  const uint32_t h = hash_of(token);
  Slot& slot = slots_[slot_of(token, h)];
  if (slot.entry >= 0) return false;
  slot = Slot{h, static_cast<int32_t>(ids_.size())};
  arena_.append(token);
  starts_.push_back(static_cast<uint32_t>(arena_.size()));
  ids_.push_back(id);
  return true;
}

int32_t TokenTable::find(std::string_view token) const {
  if (slots_.empty()) return -1;
  const Slot& s = slots_[slot_of(token, hash_of(token))];
  return s.entry < 0 ? -1 : ids_[static_cast<size_t>(s.entry)];
}

size_t TokenTable::heap_bytes() const {
  return arena_.capacity() + starts_.capacity() * sizeof(uint32_t) + ids_.capacity() * sizeof(int32_t) +
         slots_.capacity() * sizeof(Slot);
}

void MergeTable::reserve(size_t entries) {
  if (slots_.size() < slots_for(entries)) rehash(slots_for(entries));
}

size_t MergeTable::slot_of(uint64_t key) const {
  const size_t mask = slots_.size() - 1;
  for (size_t i = mix(key) & mask;; i = (i + 1) & mask) {
    if (slots_[i].key == key || slots_[i].key == kEmpty) return i;
  }
}

void MergeTable::rehash(size_t slot_count) {
  std::vector<Slot> old = std::move(slots_);
  slots_.assign(slot_count, Slot{kEmpty, Merge{0, 0}});
  for (const Slot& s : old) {
    if (s.key != kEmpty) slots_[slot_of(s.key)] = s;
  }
}

void MergeTable::set(int32_t left, int32_t right, Merge merge) {
  if (too_full(size_ + 1, slots_.size())) rehash(slots_for(size_ + 1));
  const uint64_t key = pair_key(left, right);
  Slot& slot = slots_[slot_of(key)];
  if (slot.key == kEmpty) ++size_;
  slot = Slot{key, merge};
}

const Merge* MergeTable::find(int32_t left, int32_t right) const {
  if (slots_.empty()) return nullptr;
  const Slot& s = slots_[slot_of(pair_key(left, right))];
  return s.key == kEmpty ? nullptr : &s.merge;
}

}  // namespace loopvla::tokenizer
