// fold_norm_gamma: y = (x / rms(x) * γ) W^T = (x / rms(x)) (W diag γ)^T. Legal when every user of
// the RMSNorm reads it as the input of a linear (or gate_up_swiglu) with a float weight, and exact
// when every γ is a power of two (scaling by 2^k commutes exactly, so the result is bit-identical);
// only exact folds are made: γ moves into those weights (stored f32), the norm keeps gains of one.
// (Folding arbitrary γ measured up to 6e-6 relative on the small loop model, over the 1e-6 budget.)
// cse: nodes of one block with the same kind, operands, attributes and type compute the same
// value; later copies are replaced by the first. Loops, inputs and marked values are left alone.
#include <cmath>
#include <functional>
#include <memory>
#include <set>

#include "graph/constants.h"
#include "passes/passes.h"

namespace loopvla {
namespace {

void walk_blocks(Graph& g, std::vector<ValueId>& block, const std::function<void(std::vector<ValueId>&)>& fn) {
  fn(block);
  for (ValueId id : block) {
    if (g.node(id).region) walk_blocks(g, g.node(id).region->nodes, fn);
  }
}

std::map<ValueId, std::vector<ValueId>> users_of(Graph& g) {
  std::map<ValueId, std::vector<ValueId>> users;
  walk_blocks(g, g.top(), [&](std::vector<ValueId>& block) {
    for (ValueId id : block) {
      for (ValueId op : g.node(id).operands) users[op].push_back(id);
    }
  });
  for (const auto& [name, id] : g.outputs()) users[id].push_back(kNoValue);
  return users;
}

bool gamma_fold_legal(const Graph& g, ValueId norm, const std::vector<ValueId>& users) {
  if (users.empty()) return false;
  for (ValueId u : users) {
    if (u == kNoValue) return false;
    const Node& n = g.node(u);
    if ((n.kind != OpKind::kLinear && n.kind != OpKind::kGateUpSwiglu) || n.operands[0] != norm) return false;
    if (g.node(n.operands[1]).kind != OpKind::kWeight) return false;
    for (size_t i = 1; i < n.operands.size(); ++i) if (n.operands[i] == norm) return false;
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
  auto users = users_of(g);
  std::vector<ValueId> norms;
  walk_blocks(g, g.top(), [&](std::vector<ValueId>& block) {
    for (ValueId id : block) {
      if (g.node(id).kind == OpKind::kRmsNorm && gamma_fold_legal(g, id, users[id])) norms.push_back(id);
    }
  });
  std::map<std::pair<std::string, std::string>, ValueId> folded;  // (weight, gamma) -> folded weight
  for (ValueId norm : norms) {
    const std::string gamma_name = attr_string(g.node(g.node(norm).operands[1]), "name");
    const std::vector<float> gamma = weight_floats(*g.find_weight(gamma_name));
    for (ValueId u : users[norm]) {
      const std::string w_name = attr_string(g.node(g.node(u).operands[1]), "name");
      const auto key = std::make_pair(w_name, gamma_name);
      if (!folded.count(key)) {
        const WeightRef w = *g.find_weight(w_name);
        auto data = std::make_shared<std::vector<float>>(weight_floats(w));
        const size_t cols = static_cast<size_t>(w.shape[1]);
        for (size_t i = 0; i < data->size(); ++i) (*data)[i] *= gamma[i % cols];
        folded[key] = add_constant(g, w_name + ".gamma_folded", DType::kF32, w.shape, data);
      }
      g.node(u).operands[1] = folded[key];
    }
    g.node(norm).operands[1] = add_constant(g, gamma_name + ".ones", DType::kF32, {static_cast<int64_t>(gamma.size())},
                                            std::make_shared<std::vector<float>>(gamma.size(), 1.0f));
  }
}

void eliminate_common_subexpressions(Graph& g) {
  walk_blocks(g, g.top(), [&](std::vector<ValueId>& block) {
    std::vector<ValueId> kept;
    std::map<ValueId, ValueId> replaced;
    for (ValueId id : block) {
      Node& n = g.node(id);
      for (ValueId& op : n.operands) {
        if (const auto it = replaced.find(op); it != replaced.end()) op = it->second;
      }
      const bool candidate = n.kind != OpKind::kInput && n.kind != OpKind::kWeight && n.kind != OpKind::kLoop &&
                             n.kind != OpKind::kYield && !n.attrs.count("mark") && !n.region;
      ValueId same = kNoValue;
      if (candidate) {
        for (ValueId k : kept) {
          const Node& m = g.node(k);
          if (m.kind == n.kind && m.operands == n.operands && m.attrs == n.attrs && m.type == n.type && !m.attrs.count("mark")) {
            same = k;
            break;
          }
        }
      }
      if (same != kNoValue) {
        replaced[id] = same;
        continue;
      }
      kept.push_back(id);
    }
    if (replaced.empty()) return;
    block = kept;
    // Uses in nested bodies and outputs.
    walk_blocks(g, g.top(), [&](std::vector<ValueId>& inner) {
      for (ValueId id : inner) {
        for (ValueId& op : g.node(id).operands) {
          if (const auto it = replaced.find(op); it != replaced.end()) op = it->second;
        }
      }
    });
    for (auto& [name, id] : g.outputs()) {
      if (const auto it = replaced.find(id); it != replaced.end()) id = it->second;
    }
  });
}

}  // namespace loopvla
