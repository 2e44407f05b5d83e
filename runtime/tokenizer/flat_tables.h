// Open-addressing hash tables for the two big maps of a BPE tokenizer: vocabulary string -> id
// (151,643 entries for Qwen) and merge pair -> rank and result (151,387). std::unordered_map
// allocates one node per entry and chases a pointer per probe; these keep the strings in one
// arena and the slots in one array, which loads the 11 MB Qwen file several times faster and
// takes a fraction of the heap.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace loopvla::tokenizer {

class TokenTable {
 public:
  void reserve(size_t entries);
  // Returns false (and changes nothing) when `token` is already present.
  bool insert(std::string_view token, int32_t id);
  // The id of `token`, or -1.
  int32_t find(std::string_view token) const;
  size_t size() const { return ids_.size(); }
  // Entry i in insertion order.
  std::string_view token(size_t i) const { return std::string_view(arena_).substr(starts_[i], starts_[i + 1] - starts_[i]); }
  int32_t id(size_t i) const { return ids_[i]; }
  size_t heap_bytes() const;

 private:
  struct Slot {
    uint32_t hash;
    int32_t entry;  // index into ids_/starts_, -1 when empty
  };
  size_t slot_of(std::string_view token, uint32_t hash) const;
  void rehash(size_t slot_count);

  std::string arena_;                 // every token's bytes, back to back
  std::vector<uint32_t> starts_{0};   // entry i is arena_[starts_[i], starts_[i+1])
  std::vector<int32_t> ids_;
  std::vector<Slot> slots_;           // a power of two, at most 5/8 full
};

struct Merge {
  int32_t rank;    // position in tokenizer.json's `merges`: lower merges first
  int32_t result;  // the id of the two tokens joined
};

class MergeTable {
 public:
  void reserve(size_t entries);
  // Inserts or replaces.
  void set(int32_t left, int32_t right, Merge merge);
  const Merge* find(int32_t left, int32_t right) const;
  size_t size() const { return size_; }
  size_t heap_bytes() const { return slots_.capacity() * sizeof(Slot); }

 private:
  struct Slot {
    uint64_t key;  // kEmpty when unused; ids are non-negative so no pair has that key
    Merge merge;
  };
  static constexpr uint64_t kEmpty = ~uint64_t{0};
  size_t slot_of(uint64_t key) const;
  void rehash(size_t slot_count);

  std::vector<Slot> slots_;
  size_t size_ = 0;
};

}  // namespace loopvla::tokenizer
