// Named dimensions for generated code: kHidden, kHeads, kHeadDim, kFfn, ... found once in the
// graph, declared once as constexpr, and printed wherever a size in that role appears, so that a
// call reads `k::rms_norm(x, S, kHidden, ...)` rather than `k::rms_norm(x, S, 64, ...)`.
//
// A size is named by where it appears: the part of the model (decoder, action head, sufficiency
// head) and its role there (rows, heads, head size, width, a column of the fused q|k|v
// projection) give candidate names in order, and the first whose value matches is printed. Small
// models have coincident sizes (hidden 64 = 4 heads x 16): the order puts first the name the role
// makes likeliest, and every printed name has the size's value. A size no candidate matches stays
// a number.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla::codegen {

enum class DimRole : uint8_t {
  kRows,       // tokens: the action or sufficiency tokens
  kHeads,      // attention heads (query or key/value)
  kHeadDim,    // one head's size
  kWidth,      // the last dimension of an activation
  kQkvColumn,  // a column range of the fused q|k|v projection
  kVocab,      // the token embedding's rows
  kRopeRows,   // rows of the folded rotary tables
};

enum class ModelPart : uint8_t { kDecoder, kActionHead, kSufficiencyHead, kVision };

// The part a node belongs to, from its name (heads.action.*, heads.sufficiency.*, vision.*, else decoder).
ModelPart part_of(const std::string& node_name);

class DimensionNames {
 public:
  explicit DimensionNames(const Graph& graph);

  // `size` as the first candidate name of `role` in `part` with that value, else the number.
  std::string name(int64_t size, DimRole role, ModelPart part) const;

  // One constexpr per dimension found, with what it is.
  std::string declarations() const;

 private:
  struct Named {
    std::string name;  // or an expression of names, such as "kQDim + kKvDim"
    int64_t value = 0;
    std::string definition;  // the constexpr's initializer; empty: not declared
    std::string comment;
  };
  void add(const std::string& name, int64_t value, const std::string& definition, const std::string& comment);
  void find_decoder(const Graph& graph);
  void find_heads(const Graph& graph);
  void find_vision(const Graph& graph);
  const Named* find(const std::string& name) const;

  std::vector<Named> dims_;
};

}  // namespace loopvla::codegen
