#include "passes/loop_spec.h"

#include <algorithm>

#include "runtime/error.h"
#include "runtime/halting.h"

namespace loopvla {

void validate_loop_spec(const LoopSpec& s, int64_t layers, int64_t hidden, int64_t heads, int64_t vocab) {
  auto fail = [](const std::string& what) { throw InputError(what); };
  if (s.anchor_layers < 0) fail("--anchor-layers must be at least 0");
  if (s.loop_layers < 1) fail("--loop-layers must be at least 1");
  if (s.anchor_layers + s.loop_layers > layers) {
    fail("--anchor-layers " + std::to_string(s.anchor_layers) + " + --loop-layers " + std::to_string(s.loop_layers) +
         " exceeds the source's " + std::to_string(layers) + " decoder layers");
  }
  if (s.iterations < 1) fail("--iterations must be at least 1");
  if (s.mask != "structured" && s.mask != "causal") fail("--mask must be structured or causal");
  if (s.profile != "paper" && s.profile != "starvla") fail("--profile must be paper or starvla");
  if (!s.heads) return;
  if (s.action_tap_layer < -1 || s.action_tap_layer >= s.loop_layers) {
    fail("--action-tap-layer " + std::to_string(s.action_tap_layer) + " is outside -1.." + std::to_string(s.loop_layers - 1) + " (the loop block's layers; -1: the last)");
  }
  if (s.sufficiency_sigmoids != 1 && s.sufficiency_sigmoids != 2) fail("--sufficiency-sigmoids must be 1 or 2");
  HaltingSelection::parse_rule(s.selection);
  if (s.action_tokens < 1) fail("--action-tokens must be at least 1");
  if (s.sufficiency_tokens < 1) fail("--sufficiency-tokens must be at least 1");
  if (s.action_dim < 1) fail("--action-dim must be at least 1");
  if (s.chunk != s.action_tokens) {
    fail("--chunk " + std::to_string(s.chunk) + " must equal --action-tokens " + std::to_string(s.action_tokens) +
         ": the OFT action head maps each action token to one step of the chunk");
  }
  if (s.sufficiency_head != "cross_attention" && s.sufficiency_head != "mlp") fail("--sufficiency-head must be cross_attention or mlp");
  if (s.sufficiency_head == "cross_attention") {
    if (s.cross_attn_layers < 1) fail("--cross-attn-layers must be at least 1");
    const int64_t h = s.cross_attn_heads > 0 ? s.cross_attn_heads : heads;
    if (hidden % h != 0) fail("hidden size " + std::to_string(hidden) + " is not divisible by " + std::to_string(h) + " cross-attention heads");
  }
  if (hidden < 4) fail("hidden size must be at least 4 for the sufficiency head");
  HaltingRecipe::parse(s.recipe, s.iterations);
  for (const auto* ids : {&s.action_token_ids, &s.sufficiency_token_ids}) {
    for (int64_t id : *ids) {
      if (id < 0 || id >= vocab) fail("placeholder token id " + std::to_string(id) + " is outside the vocabulary of " + std::to_string(vocab));
    }
  }
  for (int64_t a : s.action_token_ids) {
    for (int64_t b : s.sufficiency_token_ids) {
      if (a == b) fail("token id " + std::to_string(a) + " cannot be both an action and a sufficiency placeholder");
    }
  }
  if (s.visual_tokens < 0) fail("--visual-tokens must be at least 0");
}

LoopSpec profile_spec(const std::string& profile) {
  LoopSpec s;
  s.profile = profile;
  if (profile == "paper") return s;
  if (profile != "starvla") throw InputError("--profile '" + profile + "' is not paper or starvla");
  s.anchor_layers = 4;
  s.mask = "causal";
  s.heads_use_final_norm = false;
  s.action_tap_layer = 0;
  s.sufficiency_head = "mlp";
  s.sufficiency_sigmoids = 2;
  s.recipe = "remaining:0.5";
  s.selection = "argmax";
  s.absorb_remaining = true;
  s.action_token_ids = {146663};
  s.sufficiency_token_ids = {140000, 140001, 140002};
  return s;
}

LoopSpec resolve_loop_spec(LoopSpec s, int64_t heads, int64_t vocab) {
  if (s.action_token_ids.empty()) s.action_token_ids = {vocab - 2};
  if (s.sufficiency_token_ids.empty()) s.sufficiency_token_ids = {vocab - 1};
  if (s.cross_attn_heads <= 0) s.cross_attn_heads = heads;
  return s;
}

std::vector<std::pair<std::string, std::vector<int64_t>>> head_tensor_shapes(const LoopSpec& s, int64_t hidden) {
  const int64_t h = hidden, h2 = 2 * hidden, quarter = std::max<int64_t>(1, hidden / 4);
  std::vector<std::pair<std::string, std::vector<int64_t>>> t = {
      {"tokens.action", {s.action_tokens, h}},
      {"tokens.sufficiency", {s.sufficiency_tokens, h}},
  };
  auto norm = [&](const std::string& name, int64_t dim) {
    t.push_back({name + ".weight", {dim}});
    t.push_back({name + ".bias", {dim}});
  };
  auto linear = [&](const std::string& name, int64_t out, int64_t in) {
    t.push_back({name + ".weight", {out, in}});
    t.push_back({name + ".bias", {out}});
  };
  norm("heads.action.in_norm", h);
  linear("heads.action.in_proj", h2, h);
  for (int b = 0; b < 2; ++b) {
    norm("heads.action.blocks." + std::to_string(b) + ".norm", h2);
    linear("heads.action.blocks." + std::to_string(b) + ".proj", h2, h2);
  }
  norm("heads.action.out_norm", h2);
  linear("heads.action.out_proj", s.action_dim, h2);
  if (s.sufficiency_head == "cross_attention") {
    for (int64_t l = 0; l < s.cross_attn_layers; ++l) {
      const std::string p = "heads.sufficiency.layers." + std::to_string(l);
      norm(p + ".norm", h);
      for (const char* proj : {".q_proj", ".k_proj", ".v_proj", ".o_proj"}) linear(p + proj, h, h);
    }
    norm("heads.sufficiency.out_norm", h);
    linear("heads.sufficiency.fc1", quarter, h);
  } else {
    linear("heads.sufficiency.fc1", quarter, h);
    norm("heads.sufficiency.norm", quarter);
  }
  linear("heads.sufficiency.fc2", 1, quarter);
  return t;
}

}  // namespace loopvla
