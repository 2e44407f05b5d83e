// attach_heads: LoopVLA's token placement, structured mask, per-iteration heads and halting.
#include <cmath>
#include <set>

#include "graph/builder.h"
#include "graph/rewrite.h"
#include "passes/loopvla_passes.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

constexpr double kHeadNormEps = 1e-5;  // LayerNorm eps of the heads (PyTorch's default)

ValueId only_node(const Graph& g, OpKind kind, const char* what) {
  ValueId found = kNoValue;
  for (ValueId id : g.top()) {
    if (g.node(id).kind != kind) continue;
    if (found != kNoValue) throw InputError(std::string("attach_heads: the graph has more than one ") + what);
    found = id;
  }
  if (found == kNoValue) throw InputError(std::string("attach_heads: the graph has no ") + what + " (run loopify first)");
  return found;
}

ValueId find_named(const Graph& g, const std::string& name) {
  for (ValueId id : g.top()) {
    if (g.node(id).name == name) return id;
  }
  throw InputError("attach_heads: no node named '" + name + "'");
}

class HeadBuilder {
 public:
  HeadBuilder(GraphBuilder& b, const LoopSpec& spec, int64_t hidden) : b_(b), spec_(spec), hidden_(hidden) {}

  ValueId layer_norm(ValueId x, const std::string& p) {
    return b_.op(OpKind::kLayerNorm, {x, b_.weight(p + ".weight"), b_.weight(p + ".bias")}, {{"eps", kHeadNormEps}}, p);
  }
  ValueId linear(ValueId x, const std::string& p) { return b_.linear(x, b_.weight(p + ".weight"), b_.weight(p + ".bias"), p); }
  ValueId relu(ValueId x, const std::string& name) { return b_.op(OpKind::kRelu, {x}, {}, name); }

  // OFT MLP-ResNet per action token: LN -> Linear(H, 2H) -> ReLU -> 2 x [x + ReLU(Linear(LN(x)))]
  // -> LN -> Linear(2H, J). Output [N_act, J]: action token k is step k of the chunk.
  ValueId action_head(ValueId h_act) {
    const std::string p = "heads.action";
    ValueId x = relu(linear(layer_norm(h_act, p + ".in_norm"), p + ".in_proj"), p + ".in_relu");
    for (int blk = 0; blk < 2; ++blk) {
      const std::string q = p + ".blocks." + std::to_string(blk);
      x = b_.add(x, relu(linear(layer_norm(x, q + ".norm"), q + ".proj"), q + ".relu"), q + ".residual");
    }
    return linear(layer_norm(x, p + ".out_norm"), p + ".out_proj");
  }

  // Paper: z = h_suf + PE(n); T cross-attention layers (queries from z, keys/values from h_act),
  // pre-LayerNorm with residual; mean over the sufficiency tokens; LN -> MLP -> sigmoid.
  ValueId cross_attention_head(ValueId h_suf, ValueId h_act, ValueId index) {
    const std::string p = "heads.sufficiency";
    const int64_t heads = spec_.cross_attn_heads, head_dim = hidden_ / heads;
    const ValueId pe = b_.op(OpKind::kLoopIndexEncoding, {index}, {{"dim", hidden_}, {"base", spec_.pe_base}}, p + ".loop_pe");
    ValueId z = b_.add(h_suf, pe, p + ".with_pe");
    for (int64_t t = 0; t < spec_.cross_attn_layers; ++t) {
      const std::string l = p + ".layers." + std::to_string(t);
      const ValueId q = b_.reshape(linear(layer_norm(z, l + ".norm"), l + ".q_proj"), {spec_.sufficiency_tokens, heads, head_dim}, l + ".q_heads");
      const ValueId k = b_.reshape(linear(h_act, l + ".k_proj"), {spec_.action_tokens, heads, head_dim}, l + ".k_heads");
      const ValueId v = b_.reshape(linear(h_act, l + ".v_proj"), {spec_.action_tokens, heads, head_dim}, l + ".v_heads");
      const double scale = 1.0 / std::sqrt(static_cast<double>(head_dim));
      const ValueId a = b_.op(OpKind::kAttention, {q, k, v}, {{"scale", scale}, {"mask", std::string("none")}}, l + ".cross_attn");
      const ValueId merged = b_.reshape(a, {spec_.sufficiency_tokens, hidden_}, l + ".merge");
      z = b_.add(z, linear(merged, l + ".o_proj"), l + ".residual");
    }
    const ValueId pooled = b_.op(OpKind::kMeanRows, {z}, {}, p + ".pool");
    const ValueId hidden = relu(linear(layer_norm(pooled, p + ".out_norm"), p + ".fc1"), p + ".relu");
    return score(linear(hidden, p + ".fc2"), p);
  }

  // Direct MLP (the paper's ablation, StarVLA's halting_projector) on the last sufficiency token:
  // Linear(H, H/4) -> LayerNorm -> ReLU -> Linear(H/4, 1) -> sigmoid.
  ValueId mlp_head(ValueId h_suf) {
    const std::string p = "heads.sufficiency";
    const ValueId last = b_.op(OpKind::kSliceRows, {h_suf}, {{"start", spec_.sufficiency_tokens - 1}, {"count", int64_t{1}}}, p + ".last_token");
    const ValueId hidden = relu(layer_norm(linear(last, p + ".fc1"), p + ".norm"), p + ".relu");
    return score(linear(hidden, p + ".fc2"), p);
  }

 private:
  // StarVLA's newest released code applies torch.sigmoid to a projector that already ends in
  // nn.Sigmoid: with sufficiency_sigmoids = 2 the score is σ(σ(z)).
  ValueId score(ValueId logit, const std::string& p) {
    ValueId s = b_.reshape(logit, {}, p + ".logit");
    if (spec_.sufficiency_sigmoids == 2) s = b_.op(OpKind::kSigmoid, {s}, {}, p + ".inner_sigmoid");
    return b_.op(OpKind::kSigmoid, {s}, {}, p + ".score");
  }

  GraphBuilder& b_;
  const LoopSpec& spec_;
  int64_t hidden_;
};

Attributes positions_attrs(const std::vector<int64_t>& ids, int64_t count, bool last = false) {
  Attributes attrs = {{"token_ids", ids}, {"count", count}};
  if (last) attrs["occurrences"] = std::string("last");
  return attrs;
}

// The value the action head reads in the loop body: the output of block layer `tap` (the body's
// layers are marked layers.K in order), or the iteration's result for tap = -1.
ValueId action_tap(const Graph& g, const Region& body, int64_t tap) {
  const ValueId result = g.node(body.nodes.back()).operands[0];
  if (tap < 0) return result;
  std::vector<ValueId> layer_outputs;
  for (ValueId id : body.nodes) {
    const auto mark = g.node(id).attrs.find("mark");
    if (mark == g.node(id).attrs.end()) continue;
    const auto* label = std::get_if<std::string>(&mark->second);
    if (label != nullptr && label->rfind("layers.", 0) == 0) layer_outputs.push_back(id);
  }
  if (tap >= static_cast<int64_t>(layer_outputs.size())) {
    throw InputError("attach_heads: the loop body has " + std::to_string(layer_outputs.size()) + " marked layers; no action tap layer " + std::to_string(tap));
  }
  return layer_outputs[static_cast<size_t>(tap)];
}

}  // namespace

void attach_heads(Graph& g, const LoopSpec& spec) {
  const ValueId embed = only_node(g, OpKind::kEmbed, "embed op");
  const ValueId loop = only_node(g, OpKind::kLoop, "loop");
  const ValueId ids = g.node(embed).operands[1];
  const int64_t hidden = g.node(embed).type.dims[1];
  GraphBuilder b(g);

  // Placement: visual embeddings, action and sufficiency tokens replace their placeholder rows.
  b.insert_after(embed);
  // StarVLA's placeholders are ordinary vocabulary rows that a prompt may hold elsewhere too: its
  // code takes the last occurrences (the loop tokens are the sequence's last).
  const bool last = spec.profile == "starvla";
  const ValueId act_pos = b.op(OpKind::kTokenPositions, {ids}, positions_attrs(spec.action_token_ids, spec.action_tokens, last), "place.action_positions");
  const ValueId suf_pos = b.op(OpKind::kTokenPositions, {ids}, positions_attrs(spec.sufficiency_token_ids, spec.sufficiency_tokens, last), "place.sufficiency_positions");
  ValueId h = embed;
  if (spec.visual_tokens > 0) {
    const auto image = g.attrs().find("image_token_id");
    if (image == g.attrs().end()) throw InputError("--visual-tokens needs a model with an image token id (Qwen3-VL)");
    const ValueId visual = b.input("visual_embeds", {DType::kF32, {spec.visual_tokens, hidden}});
    const ValueId vis_pos = b.op(OpKind::kTokenPositions, {ids}, positions_attrs({std::get<int64_t>(image->second)}, spec.visual_tokens), "place.visual_positions");
    h = b.op(OpKind::kScatterRows, {h, visual, vis_pos}, {}, "place.visual");
  }
  h = b.op(OpKind::kScatterRows, {h, b.weight("tokens.action"), act_pos}, {}, "place.action");
  h = b.op(OpKind::kScatterRows, {h, b.weight("tokens.sufficiency"), suf_pos}, {}, "place.sufficiency");
  ValueId types = kNoValue;
  if (spec.mask == "structured") {
    types = b.op(OpKind::kTokenTypes, {ids}, {{"action_ids", spec.action_token_ids}, {"sufficiency_ids", spec.sufficiency_token_ids}}, "place.token_types");
  }
  std::set<ValueId> placement;
  for (ValueId id : g.top()) {
    if (g.node(id).name.rfind("place.", 0) == 0) placement.insert(id);
  }
  replace_all_uses(g, embed, h, /*keep=*/placement);

  // The structured mask M in every decoder attention (anchors and loop body).
  if (types != kNoValue) {
    for_each_node(g, [&](ValueId id) {
      Node& n = g.node(id);
      if (n.kind != OpKind::kAttention || attr_string(n, "mask") != "causal") return;
      n.operands.push_back(types);
      n.attrs["mask"] = std::string("structured");
      n.attrs["action_bidirectional"] = static_cast<int64_t>(spec.action_bidirectional);
    });
  }

  // Heads after every iteration, on the iteration's hidden state.
  b.append_at_end();
  const ValueId index = g.node(loop).region->args.back();
  const ValueId h_iter = g.node(g.node(loop).region->nodes.back()).operands[0];
  const ValueId tapped = action_tap(g, *g.node(loop).region, spec.action_tap_layer);
  b.enter_body(loop);
  ValueId normed = h_iter, tapped_normed = tapped;
  if (spec.heads_use_final_norm) {
    const double eps = attr_float(g.node(find_named(g, "final_norm")), "eps");
    normed = b.rms_norm(h_iter, b.weight("model.norm.weight"), eps, "heads.final_norm");
    tapped_normed = tapped == h_iter ? normed : b.rms_norm(tapped, b.weight("model.norm.weight"), eps, "heads.action_final_norm");
  }
  HeadBuilder heads(b, spec, hidden);
  const ValueId h_act = b.op(OpKind::kGatherRows, {tapped_normed, act_pos}, {}, "heads.action_tokens");
  const ValueId h_suf = b.op(OpKind::kGatherRows, {normed, suf_pos}, {}, "heads.sufficiency_tokens");
  const ValueId action = heads.action_head(h_act);
  const ValueId score = spec.sufficiency_head == "cross_attention" ? heads.cross_attention_head(h_suf, h_act, index) : heads.mlp_head(h_suf);
  b.mark(action, "heads.action");
  b.mark(score, "heads.sufficiency");
  b.exit_body({action, score});
  Node& loop_node = g.node(loop);
  loop_node.attrs["recipe"] = spec.recipe;
  loop_node.attrs["halting_index"] = int64_t{2};
  loop_node.attrs["action_index"] = int64_t{1};
  loop_node.attrs["sufficiency_head"] = spec.sufficiency_head;
  loop_node.attrs["heads_use_final_norm"] = static_cast<int64_t>(spec.heads_use_final_norm);
  loop_node.attrs["profile"] = spec.profile;
  loop_node.attrs["selection"] = spec.selection;
  loop_node.attrs["absorb_remaining"] = static_cast<int64_t>(spec.absorb_remaining);
  loop_node.attrs["action_tap_layer"] = spec.action_tap_layer;
  loop_node.attrs["sufficiency_sigmoids"] = spec.sufficiency_sigmoids;

  // Policy outputs.
  const ValueId actions = b.loop_result(loop, 1, "actions");
  const ValueId halting_s = b.loop_result(loop, 2, "halting_s");
  auto field = [&](const char* f) { return b.op(OpKind::kLoopHalting, {loop}, {{"field", std::string(f)}}, std::string("halting.") + f); };
  const ValueId p = field("p"), remaining = field("remaining"), selected = field("selected_iteration"), run = field("iterations_run");
  const ValueId chosen = b.op(OpKind::kSelectRow, {actions, selected}, {}, "action");
  for (const auto& [name, value] : std::vector<std::pair<std::string, ValueId>>{
           {"actions", actions}, {"halting_s", halting_s}, {"halting_p", p}, {"remaining", remaining},
           {"selected_iteration", selected}, {"action", chosen}, {"iterations_run", run}}) {
    g.outputs().emplace_back(name, value);
  }
}

}  // namespace loopvla
