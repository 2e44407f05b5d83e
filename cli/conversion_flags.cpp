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

}  // namespace

void add_conversion_flags(CLI::App* sub, ConversionFlags& f) {
  LoopSpec& s = f.options.spec;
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
  sub->add_option("--recipe", s.recipe, "default halting recipe: fixed:K | optimal | adaptive:THETA")->capture_default_str();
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
  LoopSpec& spec = options.spec;
  spec.heads = !f.no_heads;
  if (f.no_heads && !f.heads.empty()) throw InputError("--heads and --no-heads contradict each other");
  if (!f.action_ids.empty()) spec.action_token_ids = parse_int_list(f.action_ids, "--action-token-ids");
  if (!f.sufficiency_ids.empty()) spec.sufficiency_token_ids = parse_int_list(f.sufficiency_ids, "--sufficiency-token-ids");
  options.heads_path = f.heads;
  options.image_grids = parse_image_grids(f.image_grids);
  return options;
}

}  // namespace loopvla::cli
