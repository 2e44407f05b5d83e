#include <iostream>
#include <memory>
#include <sstream>

#include "cli/commands.h"
#include "cli/conversion_flags.h"
#include "importer/starvla_run.h"
#include "pipeline/client_resize.h"
#include "pipeline/convert.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_convert(CLI::App& app) {
  struct Args {
    std::string source, out, print_after, base_model, checkpoint, embodiment = "franka", frame_size = "224x224";
    int64_t views = 2;
    ConversionFlags flags;
    bool time_passes = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("convert", "Convert an HF decoder checkpoint, or a StarVLA LoopOFT run, into a LoopVLA loop-form model");
  sub->add_option("SOURCE", args->source, "HF checkpoint directory, or a StarVLA run directory (config.yaml, checkpoints/) with --base-model")->required();
  sub->add_option("--base-model", args->base_model, "StarVLA runs: the HF Qwen3-VL directory the run was trained from (config, tokenizer, preprocessor)");
  sub->add_option("--checkpoint", args->checkpoint, "StarVLA runs: the checkpoint file (default: the highest steps_<N>)");
  sub->add_option("--embodiment", args->embodiment, "StarVLA runs: the dataset_statistics.json key of the action statistics")->capture_default_str();
  sub->add_option("--frame-size", args->frame_size, "StarVLA runs: WxH of the frames the client sends")->capture_default_str();
  sub->add_option("--views", args->views, "StarVLA runs: camera views per step (primary, wrist)")->capture_default_str();
  sub->add_option("-o,--output", args->out, "loop-form .safetensors file to write")->required();
  add_conversion_flags(sub, args->flags);
  sub->add_option("--print-after", args->print_after, "dump the graph after a pass (truncate, loopify, attach_heads, dce, all)");
  sub->add_flag("--time-passes", args->time_passes, "report each pass's time");
  return [args] {
    const bool run = is_starvla_run(args->source);
    // A StarVLA run means its code's semantics unless --profile says otherwise.
    if (run && args->flags.app->count("--profile") == 0) args->flags.options.spec.profile = "starvla";
    ConvertOptions options = conversion_options(args->flags);
    const LoopSpec& spec = options.spec;
    if (!args->print_after.empty()) options.passes.print_after.insert(args->print_after);
    options.passes.time_passes = args->time_passes;
    options.passes.log = &std::cout;
    if (run != !args->base_model.empty()) {
      throw InputError(run ? args->source + " is a StarVLA run: give --base-model BASE_DIR (the HF Qwen3-VL directory it was trained from)"
                           : "--base-model applies to a StarVLA run directory (with config.yaml), which " + args->source + " is not");
    }
    nlohmann::json config;
    if (run) {
      StarvlaSource source{args->source, args->base_model, args->checkpoint, args->embodiment, args->flags.app->count("--recipe") > 0};
      parse_resize_spec(args->frame_size, source.frame_width, source.frame_height, "--frame-size");
      source.views = args->views;
      config = convert_starvla_run(source, args->out, options);
    } else {
      config = convert_checkpoint(args->source, args->out, options);
    }
    const auto& loop = config["loop"];
    std::cout << "wrote " << args->out << ": " << loop["anchor_layers"] << " anchor + " << loop["loop_layers"] << " loop layers x "
              << loop["iterations"] << " iterations, " << config["parameters"] << " parameters (source " << config["source"]["parameters"] << ")"
              << (spec.heads ? (config["heads_trained"].get<bool>() ? ", trained heads" : ", untrained heads") : ", no heads") << "\n";
    return 0;
  };
}

}  // namespace loopvla::cli
