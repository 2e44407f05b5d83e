#include "cli/conversion_flags.h"

#include "cli/flag_lists.h"
#include "runtime/error.h"

#include <algorithm>
#include <cstdio>

namespace loopvla::cli {

namespace {

// "1x16x16,1x8x12" -> grids; InputError naming the item that is not TxHxW.
std::vector<ImageGrid> parse_image_grids(const std::string& text) {
  std::vector<ImageGrid> grids;
  if (text.empty()) return grids;
  size_t start = 0;
  while (start <= text.size()) {
    const size_t end = std::min(text.find(',', start), text.size());
    const std::string item = text.substr(start, end - start);
    long long t = 0, h = 0, w = 0;
    char x1 = 0, x2 = 0;
    int consumed = 0;
    if (std::sscanf(item.c_str(), "%lld%c%lld%c%lld%n", &t, &x1, &h, &x2, &w, &consumed) != 5 || x1 != 'x' || x2 != 'x' ||
        consumed != static_cast<int>(item.size())) {
      throw InputError("--image-grid: '" + item + "' is not TxHxW (e.g. 1x16x16)");
    }
    const ImageGrid g{static_cast<int64_t>(t), static_cast<int64_t>(h), static_cast<int64_t>(w)};
    grids.push_back(g);
    start = end + 1;
  }
  return grids;
}

// The knobs a profile sets, each with the flag that overrides it.
struct ProfileKnob {
  const char* flag;
  void (*take)(LoopSpec& to, const LoopSpec& from);
};
constexpr ProfileKnob kProfileKnobs[] = {
    {"--anchor-layers", [](LoopSpec& t, const LoopSpec& f) { t.anchor_layers = f.anchor_layers; }},
    {"--mask", [](LoopSpec& t, const LoopSpec& f) { t.mask = f.mask; }},
    {"--heads-final-norm", [](LoopSpec& t, const LoopSpec& f) { t.heads_use_final_norm = f.heads_use_final_norm; }},
    {"--action-tap-layer", [](LoopSpec& t, const LoopSpec& f) { t.action_tap_layer = f.action_tap_layer; }},
    {"--sufficiency-head", [](LoopSpec& t, const LoopSpec& f) { t.sufficiency_head = f.sufficiency_head; }},
    {"--sufficiency-sigmoids", [](LoopSpec& t, const LoopSpec& f) { t.sufficiency_sigmoids = f.sufficiency_sigmoids; }},
    {"--recipe", [](LoopSpec& t, const LoopSpec& f) { t.recipe = f.recipe; }},
    {"--selection", [](LoopSpec& t, const LoopSpec& f) { t.selection = f.selection; }},
    {"--absorb-remaining", [](LoopSpec& t, const LoopSpec& f) { t.absorb_remaining = f.absorb_remaining; }},
    {"--action-token-ids", [](LoopSpec& t, const LoopSpec& f) { t.action_token_ids = f.action_token_ids; }},
    {"--sufficiency-token-ids", [](LoopSpec& t, const LoopSpec& f) { t.sufficiency_token_ids = f.sufficiency_token_ids; }},
};

// The profile's spec, with every knob whose flag was given taken from the flags instead.
LoopSpec spec_with_profile(const ConversionFlags& f, const LoopSpec& parsed) {
  LoopSpec spec = parsed;
  const LoopSpec profile = profile_spec(parsed.profile);
  for (const ProfileKnob& knob : kProfileKnobs) {
    if (f.app == nullptr || f.app->count(knob.flag) == 0) knob.take(spec, profile);
  }
  return spec;
}

}  // namespace

void add_conversion_flags(CLI::App* sub, ConversionFlags& f) {
  f.app = sub;
  LoopSpec& s = f.options.spec;
  sub->add_option("--profile", s.profile, "semantics the knobs default to: paper | starvla (the authors' released LoopOFT code)")->capture_default_str();
  sub->add_option("--action-tap-layer", s.action_tap_layer, "loop-block layer whose output the action head reads (-1: the last)")->capture_default_str();
  sub->add_option("--sufficiency-sigmoids", s.sufficiency_sigmoids, "1, or 2 for StarVLA's double sigmoid")->capture_default_str();
  sub->add_option("--selection", s.selection, "selected iteration: argmax | last")->capture_default_str();
  sub->add_flag("--absorb-remaining", s.absorb_remaining, "the last p absorbs the remaining mass after the loop (StarVLA)");
  sub->add_option("--heads-final-norm", f.heads_final_norm, "on | off: the decoder's final RMSNorm before the heads (default: the profile's)");
  sub->add_option("--anchor-layers", s.anchor_layers, "P: decoder layers kept as anchors")->capture_default_str();
  sub->add_option("--loop-layers", s.loop_layers, "L: layers of the shared loop block")->capture_default_str();
  sub->add_option("--iterations", s.iterations, "N: loop bound")->capture_default_str();
  sub->add_option("--action-tokens", s.action_tokens, "learnable action tokens")->capture_default_str();
  sub->add_option("--sufficiency-tokens", s.sufficiency_tokens, "learnable sufficiency tokens")->capture_default_str();
  sub->add_option("--chunk", s.chunk, "actions per chunk (c)")->capture_default_str();
  sub->add_option("--action-dim", s.action_dim, "degrees of freedom (J)")->capture_default_str();
  sub->add_option("--sufficiency-head", s.sufficiency_head, "cross_attention | mlp")->capture_default_str();
  sub->add_option("--cross-attn-layers", s.cross_attn_layers, "T: cross-attention layers of the sufficiency head")->capture_default_str();
  sub->add_option("--mask", s.mask, "structured | causal")->capture_default_str();
  sub->add_flag("--action-bidirectional", s.action_bidirectional, "action tokens attend to each other (OFT-style)");
  sub->add_option("--recipe", s.recipe, "default halting recipe: fixed:K | optimal | adaptive:THETA | remaining:TAU")->capture_default_str();
  sub->add_option("--action-token-ids", f.action_ids, "placeholder ids for action tokens (default vocab-2)");
  sub->add_option("--sufficiency-token-ids", f.sufficiency_ids, "placeholder ids for sufficiency tokens (default vocab-1)");
  sub->add_option("--visual-tokens", s.visual_tokens, "image-pad tokens replaced by the visual_embeds input")->capture_default_str();
  sub->add_option("--image-grid", f.image_grids, "Qwen3-VL: the images' grids as TxHxW in patches, comma-separated (the tower is built for them)");
  sub->add_option("--heads", f.heads, "trained heads (.safetensors, documented names)");
  sub->add_option("--seed", f.options.seed, "seed of the untrained head initialization")->capture_default_str();
  sub->add_flag("--no-heads", f.no_heads, "the loop without tokens or heads, for equivalence checks");
}

ConvertOptions conversion_options(const ConversionFlags& f) {
  ConvertOptions options = f.options;
  LoopSpec parsed = f.options.spec;
  if (!f.action_ids.empty()) parsed.action_token_ids = parse_int_list(f.action_ids, "--action-token-ids");
  if (!f.sufficiency_ids.empty()) parsed.sufficiency_token_ids = parse_int_list(f.sufficiency_ids, "--sufficiency-token-ids");
  if (!f.heads_final_norm.empty()) {
    if (f.heads_final_norm != "on" && f.heads_final_norm != "off") throw InputError("--heads-final-norm must be on or off, not '" + f.heads_final_norm + "'");
    parsed.heads_use_final_norm = f.heads_final_norm == "on";
  }
  options.spec = spec_with_profile(f, parsed);
  LoopSpec& spec = options.spec;
  spec.heads = !f.no_heads;
  if (f.no_heads && !f.heads.empty()) throw InputError("--heads and --no-heads contradict each other");
  options.heads_path = f.heads;
  options.image_grids = parse_image_grids(f.image_grids);
  return options;
}

}  // namespace loopvla::cli
