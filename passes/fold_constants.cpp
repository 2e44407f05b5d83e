// fold_constants: values that depend on nothing a control step supplies become constant weights.
//  - RoPE cos/sin: one pair of 1-D tables [positions, head_dim/2] per distinct rope configuration,
//    for positions below min(seq_bound, kMaxTablePositions); rope reads them (M-RoPE picks each
//    pair's axis at run time) and computes positions past the table as before.
//  - Loop-index encodings: PE(1..N) as a table [N, dim] read by select_row with the loop index.
// Tables are filled by the same kernels that computed the values, so results are bit-identical.
#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>
#include <memory>

#include "graph/constants.h"
#include "graph/ops.h"
#include "graph/rewrite.h"
#include "interpreter/kernel_params.h"
#include "passes/passes.h"
#include "runtime/kernels.h"
#include "runtime/vision_kernels.h"

namespace loopvla {
namespace {

constexpr int64_t kMaxTablePositions = 8192;

// The 1-D parameters: a table row depends only on the position value, not on the M-RoPE axis.
kernels::RopeParams one_dimensional(const Node& rope, int64_t head_dim) {
  kernels::RopeParams p = rope_params_of(rope, head_dim);
  p.mrope_section.clear();
  return p;
}

// The attributes that decide a rope table's values (not the M-RoPE axis choice).
std::string table_key(const Node& rope, int64_t head_dim) {
  std::string key = "d" + std::to_string(head_dim);
  for (const char* a : {"theta", "rope_type", "factor", "low_freq_factor", "high_freq_factor", "original_max_positions"}) {
    if (rope.attrs.count(a)) key += std::string(".") + a + "=" + (std::holds_alternative<std::string>(rope.attrs.at(a)) ? std::get<std::string>(rope.attrs.at(a)) : std::to_string(attr_float(rope, a)));
  }
  return key;
}

// Rows of a vision op's output: the patches of its grids.
int64_t grid_patches(const std::vector<int64_t>& grids) {
  int64_t patches = 0;
  for (size_t i = 0; i + 2 < grids.size(); i += 3) patches += grids[i] * grids[i + 1] * grids[i + 2];
  return patches;
}

// The pos_embed table resampled to the grids, as a constant.
ValueId folded_pos_embed(Graph& g, const Node& n) {
  const Node& table = g.node(n.operands[0]);
  if (table.kind != OpKind::kWeight) throw std::logic_error(n.name + ": the position table is not a constant");
  const std::vector<float> values = weight_floats(*g.find_weight(attr_string(table, "name")));
  const int64_t dim = table.type.dims[1];
  const auto side = static_cast<int64_t>(std::llround(std::sqrt(static_cast<double>(table.type.dims[0]))));
  const std::vector<int64_t>& grids = attr_ints(n, "grids");
  auto out = std::make_shared<std::vector<float>>(static_cast<size_t>(grid_patches(grids) * dim));
  kernels::vision_pos_embed(values.data(), side, dim, grids, attr_int(n, "merge"), out->data());
  return add_constant(g, "constants." + n.name, DType::kF32, {grid_patches(grids), dim}, out);
}

}  // namespace

void fold_vision_constants(Graph& g) {
  std::vector<ValueId> work;
  for_each_node(g, [&](ValueId id) { work.push_back(id); });
  std::map<std::string, std::pair<ValueId, ValueId>> rope_tables;
  std::set<ValueId> folded;
  for (ValueId id : work) {
    // g.node(id) is read before add_constant grows the node arena, never held across it.
    if (g.node(id).kind == OpKind::kVisionPosEmbed) {
      replace_all_uses(g, id, folded_pos_embed(g, g.node(id)));
      folded.insert(id);
    } else if (g.node(id).kind == OpKind::kVisionRope && g.node(id).operands.size() == 1) {
      const Attributes attrs = g.node(id).attrs;
      const int64_t head_dim = g.node(id).type.dims[2], patches = g.node(id).type.dims[0];
      const std::string key = vision_rope_table_key(g.node(id));
      Node n;  // the attributes alone, for attr_* lookups
      n.attrs = attrs;
      n.name = g.node(id).name;
      const std::vector<int64_t> grids = attr_ints(n, "grids");
      if (!rope_tables.count(key)) {
        auto cos_t = std::make_shared<std::vector<float>>(static_cast<size_t>(patches * head_dim / 2));
        auto sin_t = std::make_shared<std::vector<float>>(cos_t->size());
        kernels::vision_rope_tables(head_dim, grids, attr_int(n, "merge"), attr_float(n, "theta"), cos_t->data(), sin_t->data());
        const std::string base = "constants.vision.rope" + std::to_string(rope_tables.size());
        rope_tables[key] = {add_constant(g, base + ".cos", DType::kF32, {patches, head_dim / 2}, cos_t),
                            add_constant(g, base + ".sin", DType::kF32, {patches, head_dim / 2}, sin_t)};
      }
      g.node(id).operands.push_back(rope_tables[key].first);
      g.node(id).operands.push_back(rope_tables[key].second);
    }
  }
  if (folded.empty()) return;
  for_each_block(g, [&](std::vector<ValueId>& block) { std::erase_if(block, [&](ValueId id) { return folded.count(id) > 0; }); });
}

void fold_constants(Graph& g) {
  const int64_t rows = std::min(g.seq_bound(), kMaxTablePositions);
  std::map<std::string, std::pair<ValueId, ValueId>> rope_tables;
  int table_count = 0;
  std::vector<std::pair<ValueId, ValueId>> work;  // (node, enclosing loop)
  for_each_site(g, [&](const NodeSite& site) { work.emplace_back(site.id(), site.loop); });
  for (const auto& [id, loop] : work) {
    const OpKind kind = g.node(id).kind;
    if (kind == OpKind::kRope && g.node(id).operands.size() == 2) {
      const int64_t head_dim = g.node(id).type.dims[2];
      const std::string key = table_key(g.node(id), head_dim);
      if (!rope_tables.count(key)) {
        const kernels::RopeParams p = one_dimensional(g.node(id), head_dim);
        std::vector<int64_t> positions(static_cast<size_t>(rows));
        for (int64_t i = 0; i < rows; ++i) positions[static_cast<size_t>(i)] = i;
        auto cos_t = std::make_shared<std::vector<float>>(static_cast<size_t>(rows * head_dim / 2));
        auto sin_t = std::make_shared<std::vector<float>>(cos_t->size());
        kernels::rope_tables(p, positions.data(), rows, cos_t->data(), sin_t->data());
        const std::string base = "constants.rope" + std::to_string(table_count++);
        const ValueId c = add_constant(g, base + ".cos", DType::kF32, {rows, head_dim / 2}, cos_t);
        const ValueId s = add_constant(g, base + ".sin", DType::kF32, {rows, head_dim / 2}, sin_t);
        rope_tables[key] = {c, s};
      }
      g.node(id).operands.push_back(rope_tables[key].first);
      g.node(id).operands.push_back(rope_tables[key].second);
    } else if (kind == OpKind::kLoopIndexEncoding && loop != kNoValue && g.node(id).operands[0] == g.node(loop).region->args.back()) {
      const int64_t bound = attr_int(g.node(loop), "bound");
      const int64_t dim = attr_int(g.node(id), "dim");
      const double base = attr_float(g.node(id), "base");
      auto table = std::make_shared<std::vector<float>>(static_cast<size_t>(bound * dim));
      for (int64_t n = 1; n <= bound; ++n) kernels::loop_index_encoding(n, dim, base, table->data() + (n - 1) * dim);
      const ValueId t = add_constant(g, "constants." + g.node(id).name, DType::kF32, {bound, dim}, table);
      Node& node = g.node(id);
      node.kind = OpKind::kSelectRow;
      node.operands = {t, node.operands[0]};
      node.attrs = {{"index_base", int64_t{0}}};
    }
  }
}

}  // namespace loopvla
