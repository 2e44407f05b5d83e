#include "passes/parameters.h"

#include <map>

#include "graph/rewrite.h"

namespace loopvla {
namespace {

enum class Role : uint8_t { kLearned, kConstantTable, kScale, kQuantizedPayload };

// How a node reads its operand `i`, where that says the operand is not a learned weight.
Role role_of_operand(const Node& user, size_t i) {
  switch (user.kind) {
    case OpKind::kRope: return i >= 2 ? Role::kConstantTable : Role::kLearned;  // cos/sin tables
    case OpKind::kSelectRow: return i == 0 ? Role::kConstantTable : Role::kLearned;  // a folded stack
    case OpKind::kDequantize: return i == 0 ? Role::kQuantizedPayload : Role::kScale;
    default: return Role::kLearned;
  }
}

int64_t element_count(const Type& t) {
  int64_t n = 1;
  for (int64_t d : t.dims) n *= d;
  return n;
}

}  // namespace

ParameterCount count_parameters(const Graph& g) {
  std::map<ValueId, std::pair<Role, int64_t>> weights;  // weight node -> role, learned elements
  for_each_node(g, [&](ValueId id) {
    const Node& n = g.node(id);
    for (size_t i = 0; i < n.operands.size(); ++i) {
      const ValueId op = n.operands[i];
      if (g.node(op).kind != OpKind::kWeight) continue;
      const Role role = role_of_operand(n, i);
      // A payload stands for the float weight it dequantizes to (int4 packs two codes a byte).
      const int64_t count = role == Role::kQuantizedPayload ? element_count(n.type) : element_count(g.node(op).type);
      weights[op] = {role, count};
    }
  });
  ParameterCount out;
  for (const auto& [id, use] : weights) {
    const auto& [role, count] = use;
    if (role == Role::kConstantTable) out.constants += count;
    else if (role == Role::kScale) out.quantization_scales += count;
    else out.learned += count;
  }
  return out;
}

}  // namespace loopvla
