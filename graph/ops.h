// The op table: for every op kind, in one row, its printed name, how many operands it takes, the
// attributes it accepts (checked by the verifier), its traits and how its FLOPs are counted.
// Passes, the interpreter, codegen and the reports read a trait here instead of re-deriving it
// from a list of kinds, so a new op is described once (its typing rule lives in type_rules.cpp,
// its kernel in the interpreter and codegen).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "graph/ir.h"

namespace loopvla {

enum class AttrType : uint8_t { kInt, kFloat, kString, kInts, kFloats };

struct AttrSpec {
  std::string_view name;
  AttrType type;
  bool required;
};

// How a node's FLOPs are counted (passes/flops.h): 2*rows*N*K for a product with the [N, K]
// weight operand (a fused projection counts its stacked weight, so fusion moves FLOPs and never
// drops them); 4*Sq*Sk*H*D for attention (QK^T and PV, dense); the sum of 4*L*L*H*D over the
// segments of a segment attention. Norms and elementwise ops count 0.
enum class FlopRule : uint8_t { kNone, kWeightProduct, kAttention, kSegmentAttention };

struct OpInfo {
  OpKind kind;
  std::string_view name;
  uint8_t min_operands, max_operands;
  std::span<const AttrSpec> attrs = {};  // beyond the ones every node may carry (kCommonAttrs)
  // The operand holding the [N, K] matrix the op multiplies by (-1: none): packed in the linear
  // layout by the interpreter and codegen, quantizable, where norm gains fold.
  int8_t weight_operand = -1;
  bool leaf = false;         // no operands; defines a value from outside (input, weight, block_arg)
  bool elementwise = false;  // each output element from the same element of its operands
  bool view = false;         // the result is its operand's bytes under another shape
  bool structure = false;    // loop machinery (region op, terminator): never merged or moved
  FlopRule flops = FlopRule::kNone;
};

// Attributes any node may carry: a `--mark all` label and the memory plan's arena offset.
extern const std::span<const AttrSpec> kCommonAttrs;

const OpInfo& op_info(OpKind kind);

// What is wrong with the node's attributes, naming the attribute (empty: nothing): one the op does
// not declare, one it requires that is missing, or one of the wrong type (ints pass for floats).
std::string attribute_problem(const Node& node);

// What fixes a vision_rope node's cos / sin tables (head_dim, merge, theta exactly, grids), as a
// key: nodes with equal keys share one table (fold_vision_constants, the interpreter's cache).
std::string vision_rope_table_key(const Node& node);

}  // namespace loopvla
