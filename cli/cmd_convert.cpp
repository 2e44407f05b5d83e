#include <iostream>
#include <memory>
#include <sstream>

#include "cli/commands.h"
#include "cli/flag_lists.h"
#include "pipeline/convert.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_convert(CLI::App& app) {
  struct Args {
    std::string source, out, heads, action_ids, sufficiency_ids, print_after;
    ConvertOptions options;
    bool no_heads = false;
    bool time_passes = false;
  };
  auto args = std::make_shared<Args>();
  LoopSpec& s = args->options.spec;
  CLI::App* sub = app.add_subcommand("convert", "Convert an HF decoder checkpoint into a LoopVLA loop-form model");
  sub->add_option("HF_DIR", args->source, "HF checkpoint directory")->required();
  sub->add_option("-o,--output", args->out, "loop-form .safetensors file to write")->required();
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
  sub->add_option("--action-token-ids", args->action_ids, "placeholder ids for action tokens (default vocab-2)");
  sub->add_option("--sufficiency-token-ids", args->sufficiency_ids, "placeholder ids for sufficiency tokens (default vocab-1)");
  sub->add_option("--visual-tokens", s.visual_tokens, "image-pad tokens replaced by the visual_embeds input")->capture_default_str();
  sub->add_option("--heads", args->heads, "trained heads (.safetensors, documented names)");
  sub->add_option("--seed", args->options.seed, "seed of the untrained head initialization")->capture_default_str();
  sub->add_flag("--no-heads", args->no_heads, "the loop without tokens or heads, for equivalence checks");
  sub->add_option("--print-after", args->print_after, "dump the graph after a pass (truncate, loopify, attach_heads, dce, all)");
  sub->add_flag("--time-passes", args->time_passes, "report each pass's time");
  return [args] {
    LoopSpec& spec = args->options.spec;
    spec.heads = !args->no_heads;
    if (args->no_heads && !args->heads.empty()) throw InputError("--heads and --no-heads contradict each other");
    if (!args->action_ids.empty()) spec.action_token_ids = parse_int_list(args->action_ids, "--action-token-ids");
    if (!args->sufficiency_ids.empty()) spec.sufficiency_token_ids = parse_int_list(args->sufficiency_ids, "--sufficiency-token-ids");
    args->options.heads_path = args->heads;
    if (!args->print_after.empty()) args->options.passes.print_after.insert(args->print_after);
    args->options.passes.time_passes = args->time_passes;
    args->options.passes.log = &std::cout;
    const auto config = convert_checkpoint(args->source, args->out, args->options);
    const auto& loop = config["loop"];
    std::cout << "wrote " << args->out << ": " << loop["anchor_layers"] << " anchor + " << loop["loop_layers"] << " loop layers x "
              << loop["iterations"] << " iterations, " << config["parameters"] << " parameters (source "
              << config["source"]["parameters"] << ")" << (spec.heads ? (config["heads_trained"].get<bool>() ? ", trained heads" : ", untrained heads") : ", no heads")
              << "\n";
    return 0;
  };
}

}  // namespace loopvla::cli
