#include "codegen/dimension_names.h"

#include <functional>
#include <map>
#include <sstream>


namespace loopvla::codegen {
namespace {

// Every node in execution order, loop bodies where their loop is.
void visit(const Graph& g, const std::vector<ValueId>& block, const std::function<void(const Node&)>& fn) {
  for (ValueId id : block) {
    const Node& n = g.node(id);
    fn(n);
    if (n.region) visit(g, n.region->nodes, fn);
  }
}

// The first node of `kind` in `part` (and, when given, satisfying `also`), or null.
const Node* first(const Graph& g, OpKind kind, ModelPart part, const std::function<bool(const Node&)>& also = nullptr) {
  const Node* found = nullptr;
  visit(g, g.top(), [&](const Node& n) {
    if (found == nullptr && n.kind == kind && part_of(n.name) == part && (!also || also(n))) found = &n;
  });
  return found;
}

// Candidate names per role and part, most likely first.
const std::vector<std::string>& candidates(DimRole role, ModelPart part) {
  using Key = std::pair<DimRole, ModelPart>;
  static const std::map<Key, std::vector<std::string>> table = {
      {{DimRole::kRows, ModelPart::kDecoder}, {"kActionTokens", "kSufficiencyTokens", "kImageTokens"}},
      {{DimRole::kRows, ModelPart::kVision}, {"kPatches", "kImageTokens"}},
      {{DimRole::kHeads, ModelPart::kVision}, {"kVisionHeads"}},
      {{DimRole::kHeadDim, ModelPart::kVision}, {"kVisionHeadDim"}},
      {{DimRole::kWidth, ModelPart::kVision}, {"kVisionHidden", "kVisionFfn", "kPatchValues", "kVisionMerged", "kHidden"}},
      {{DimRole::kQkvColumn, ModelPart::kVision}, {"kVisionQkvDim", "kVisionHidden"}},
      {{DimRole::kRows, ModelPart::kActionHead}, {"kActionTokens"}},
      {{DimRole::kRows, ModelPart::kSufficiencyHead}, {"kSufficiencyTokens", "kActionTokens"}},
      {{DimRole::kHeads, ModelPart::kDecoder}, {"kHeads", "kKvHeads"}},
      {{DimRole::kHeads, ModelPart::kSufficiencyHead}, {"kSufficiencyHeads"}},
      {{DimRole::kHeadDim, ModelPart::kDecoder}, {"kHeadDim"}},
      {{DimRole::kHeadDim, ModelPart::kSufficiencyHead}, {"kSufficiencyHeadDim"}},
      {{DimRole::kWidth, ModelPart::kDecoder}, {"kHidden", "kFfn", "kQDim", "kKvDim", "kActionDim"}},
      {{DimRole::kWidth, ModelPart::kActionHead}, {"kHidden", "kActionWidth", "kActionDim"}},
      {{DimRole::kWidth, ModelPart::kSufficiencyHead}, {"kHidden"}},
      {{DimRole::kQkvColumn, ModelPart::kDecoder}, {"kQkvDim", "kQDim", "kKvDim", "kQDim + kKvDim"}},
      {{DimRole::kVocab, ModelPart::kDecoder}, {"kVocab"}},
      {{DimRole::kRopeRows, ModelPart::kDecoder}, {"kRopeTableRows"}},
  };
  static const std::vector<std::string> none;
  const auto it = table.find({role, part});
  return it == table.end() ? none : it->second;
}

}  // namespace

ModelPart part_of(const std::string& node_name) {
  if (node_name.rfind("heads.action.", 0) == 0) return ModelPart::kActionHead;
  if (node_name.rfind("heads.sufficiency.", 0) == 0) return ModelPart::kSufficiencyHead;
  if (node_name.rfind("vision.", 0) == 0) return ModelPart::kVision;
  return ModelPart::kDecoder;
}

DimensionNames::DimensionNames(const Graph& graph) {
  find_decoder(graph);
  find_heads(graph);
  find_vision(graph);
}

void DimensionNames::add(const std::string& name, int64_t value, const std::string& definition, const std::string& comment) {
  if (find(name) == nullptr) dims_.push_back({name, value, definition, comment});
}

const DimensionNames::Named* DimensionNames::find(const std::string& name) const {
  for (const Named& d : dims_) {
    if (d.name == name) return &d;
  }
  return nullptr;
}

// Sizes of the decoder: the embedding, the first self-attention (its queries span the sequence)
// and the first MLP.
void DimensionNames::find_decoder(const Graph& g) {
  if (const Node* embed = first(g, OpKind::kEmbed, ModelPart::kDecoder)) {
    const Type& table = g.node(embed->operands[0]).type;
    add("kVocab", table.dims[0], std::to_string(table.dims[0]), "token embedding rows");
    add("kHidden", table.dims[1], std::to_string(table.dims[1]), "decoder width");
  }
  const Node* attention = first(g, OpKind::kAttention, ModelPart::kDecoder, [&](const Node& n) { return g.node(n.operands[0]).type.dims[0] == kSeqDim; });
  if (attention != nullptr) {
    const Type& q = g.node(attention->operands[0]).type;
    const Type& k = g.node(attention->operands[1]).type;
    add("kHeads", q.dims[1], std::to_string(q.dims[1]), "query heads");
    add("kKvHeads", k.dims[1], std::to_string(k.dims[1]), "key/value heads (grouped-query attention)");
    add("kHeadDim", q.dims[2], std::to_string(q.dims[2]), "one head's size");
    add("kQDim", q.dims[1] * q.dims[2], "kHeads * kHeadDim", "");
    add("kKvDim", k.dims[1] * k.dims[2], "kKvHeads * kHeadDim", "");
    add("kQkvDim", q.dims[1] * q.dims[2] + 2 * k.dims[1] * k.dims[2], "kQDim + 2 * kKvDim", "the fused q|k|v projection");
    add("kQDim + kKvDim", q.dims[1] * q.dims[2] + k.dims[1] * k.dims[2], "", "");
  }
  if (const Node* mlp = first(g, OpKind::kGateUpSwiglu, ModelPart::kDecoder)) {
    const int64_t f = g.node(mlp->operands[1]).type.dims[0] / 2;
    add("kFfn", f, std::to_string(f), "MLP width");
  } else if (const Node* silu = first(g, OpKind::kSilu, ModelPart::kDecoder)) {
    add("kFfn", silu->type.dims.back(), std::to_string(silu->type.dims.back()), "MLP width");
  }
  if (const Node* rope = first(g, OpKind::kRope, ModelPart::kDecoder, [](const Node& n) { return n.operands.size() == 4; })) {
    const int64_t rows = g.node(rope->operands[2]).type.dims[0];
    add("kRopeTableRows", rows, std::to_string(rows), "positions of the folded rotary tables");
  }
}

// Sizes of the heads: the placeholder counts, the action chunk, the action MLP's width and the
// sufficiency head's cross-attention.
void DimensionNames::find_heads(const Graph& g) {
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind != OpKind::kTokenPositions) continue;
    if (n.name == "place.action_positions") add("kActionTokens", attr_int(n, "count"), std::to_string(attr_int(n, "count")), "action tokens (placeholders)");
    if (n.name == "place.sufficiency_positions") {
      add("kSufficiencyTokens", attr_int(n, "count"), std::to_string(attr_int(n, "count")), "sufficiency tokens (placeholders)");
    }
  }
  for (const auto& [name, id] : g.outputs()) {
    const Type& t = g.node(id).type;
    if (name == "action" && t.dims.size() == 2) add("kActionDim", t.dims[1], std::to_string(t.dims[1]), "degrees of freedom per action step");
  }
  if (const Node* linear = first(g, OpKind::kLinear, ModelPart::kActionHead)) {
    const int64_t width = g.node(linear->operands[1]).type.dims[0];
    add("kActionWidth", width, std::to_string(width), "the action head's MLP width");
  }
  if (const Node* attention = first(g, OpKind::kAttention, ModelPart::kSufficiencyHead)) {
    const Type& q = g.node(attention->operands[0]).type;
    add("kSufficiencyHeads", q.dims[1], std::to_string(q.dims[1]), "the sufficiency head's cross-attention heads");
    add("kSufficiencyHeadDim", q.dims[2], std::to_string(q.dims[2]), "");
  }
}

// Sizes of the vision tower: the first block's attention and MLP, the patch rows and the merger.
void DimensionNames::find_vision(const Graph& g) {
  if (const Node* attention = first(g, OpKind::kSegmentAttention, ModelPart::kVision)) {
    const Type& q = g.node(attention->operands[0]).type;
    add("kPatches", q.dims[0], std::to_string(q.dims[0]), "the vision tower's rows: every image's patches");
    add("kVisionHeads", q.dims[1], std::to_string(q.dims[1]), "the vision tower's attention heads");
    add("kVisionHeadDim", q.dims[2], std::to_string(q.dims[2]), "");
    add("kVisionHidden", q.dims[1] * q.dims[2], "kVisionHeads * kVisionHeadDim", "the vision tower's width");
    add("kVisionQkvDim", 3 * q.dims[1] * q.dims[2], "3 * kVisionHidden", "its fused q|k|v projection");
  }
  if (const Node* embed = first(g, OpKind::kLinear, ModelPart::kVision)) {
    const int64_t values = g.node(embed->operands[1]).type.dims[1];
    add("kPatchValues", values, std::to_string(values), "one pixel_values row: C * T * P * P");
  }
  if (const Node* fc1 = first(g, OpKind::kLinear, ModelPart::kVision, [](const Node& n) { return n.name.find(".mlp.fc1") != std::string::npos; })) {
    add("kVisionFfn", fc1->type.dims.back(), std::to_string(fc1->type.dims.back()), "the vision tower's MLP width");
  }
  if (const Node* merger = first(g, OpKind::kLinear, ModelPart::kVision, [](const Node& n) { return n.name == "vision.merger.fc1"; })) {
    add("kImageTokens", merger->type.dims[0], std::to_string(merger->type.dims[0]), "image tokens: patches / merge^2");
    add("kVisionMerged", merger->type.dims[1], std::to_string(merger->type.dims[1]), "a merged 2x2 block of patches");
  }
}

std::string DimensionNames::name(int64_t size, DimRole role, ModelPart part) const {
  for (const std::string& candidate : candidates(role, part)) {
    const Named* d = find(candidate);
    if (d != nullptr && d->value == size) return d->name;
  }
  return std::to_string(size);
}

std::string DimensionNames::declarations() const {
  std::ostringstream out;
  for (const Named& d : dims_) {
    if (d.definition.empty()) continue;
    out << "constexpr int64_t " << d.name << " = " << d.definition << ";";
    if (!d.comment.empty()) out << "  // " << d.comment;
    out << "\n";
  }
  return out.str();
}

}  // namespace loopvla::codegen
