// fold_norm_gamma: y = (x / rms(x) * γ) W^T = (x / rms(x)) (W diag γ)^T. Legal when every user of
// the RMSNorm reads it as the activation input of a product with a constant weight (the op table's
// weight operand: linear, gate_up_swiglu), and exact when every γ is a power of two (scaling by 2^k
// commutes exactly, so the result is bit-identical); only exact folds are made: γ moves into those
// weights (stored f32), the norm keeps gains of one.
// (Folding arbitrary γ measured up to 6e-6 relative on the small loop model, over the 1e-6 budget.)
#include <cmath>
#include <map>
#include <memory>

#include "graph/constants.h"
#include "graph/ops.h"
#include "passes/passes.h"

namespace loopvla {
namespace {

// The weight operand of `user` when it multiplies the norm's output by a constant weight, else -1.
int folded_weight_operand(const Graph& g, ValueId user, ValueId norm) {
  if (user == kNoValue) return -1;
  const Node& n = g.node(user);
  const int w = op_info(n.kind).weight_operand;
  if (w != 1 || n.operands[0] != norm || g.node(n.operands[1]).kind != OpKind::kWeight) return -1;
  for (size_t i = 1; i < n.operands.size(); ++i) {
    if (n.operands[i] == norm) return -1;
  }
  return w;
}

bool gamma_fold_legal(const Graph& g, ValueId norm, const std::vector<ValueId>& users) {
  if (users.empty()) return false;
  for (ValueId u : users) {
    if (folded_weight_operand(g, u, norm) < 0) return false;
  }
  const ValueId gamma = g.node(norm).operands[1];
  if (g.node(gamma).kind != OpKind::kWeight) return false;
  for (float v : weight_floats(*g.find_weight(attr_string(g.node(gamma), "name")))) {
    int exponent = 0;
    if (!(v > 0) || std::frexp(v, &exponent) != 0.5f) return false;  // not a power of two
  }
  return true;
}

}  // namespace

void fold_norm_gamma(Graph& g) {
  const Users users(g);
  std::vector<ValueId> norms;
  for_each_node(g, [&](ValueId id) {
    if (g.node(id).kind == OpKind::kRmsNorm && gamma_fold_legal(g, id, users.of(id))) norms.push_back(id);
  });
  std::map<std::pair<std::string, std::string>, ValueId> folded;  // (weight, gamma) -> folded weight
  for (ValueId norm : norms) {
    const std::string gamma_name = attr_string(g.node(g.node(norm).operands[1]), "name");
    const std::vector<float> gamma = weight_floats(*g.find_weight(gamma_name));
    for (ValueId u : users.of(norm)) {
      const size_t operand = static_cast<size_t>(op_info(g.node(u).kind).weight_operand);
      const std::string w_name = attr_string(g.node(g.node(u).operands[operand]), "name");
      const auto key = std::make_pair(w_name, gamma_name);
      if (!folded.count(key)) {
        const WeightRef w = *g.find_weight(w_name);
        auto data = std::make_shared<std::vector<float>>(weight_floats(w));
        const size_t cols = static_cast<size_t>(w.shape[1]);
        for (size_t i = 0; i < data->size(); ++i) (*data)[i] *= gamma[i % cols];
        folded[key] = add_constant(g, w_name + ".gamma_folded", DType::kF32, w.shape, data);
      }
      g.node(u).operands[operand] = folded[key];
    }
    g.node(norm).operands[1] = add_constant(g, gamma_name + ".ones", DType::kF32, {static_cast<int64_t>(gamma.size())},
                                            std::make_shared<std::vector<float>>(gamma.size(), 1.0f));
  }
}

}  // namespace loopvla
