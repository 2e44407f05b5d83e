#include <iostream>
#include <memory>
#include <sstream>

#include "cli/commands.h"
#include "cli/conversion_flags.h"
#include "pipeline/convert.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_convert(CLI::App& app) {
  struct Args {
    std::string source, out, print_after;
    ConversionFlags flags;
    bool time_passes = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("convert", "Convert an HF decoder checkpoint into a LoopVLA loop-form model");
  sub->add_option("HF_DIR", args->source, "HF checkpoint directory")->required();
  sub->add_option("-o,--output", args->out, "loop-form .safetensors file to write")->required();
  add_conversion_flags(sub, args->flags);
  sub->add_option("--print-after", args->print_after, "dump the graph after a pass (truncate, loopify, attach_heads, dce, all)");
  sub->add_flag("--time-passes", args->time_passes, "report each pass's time");
  return [args] {
    ConvertOptions options = conversion_options(args->flags);
    const LoopSpec& spec = options.spec;
    if (!args->print_after.empty()) options.passes.print_after.insert(args->print_after);
    options.passes.time_passes = args->time_passes;
    options.passes.log = &std::cout;
    const auto config = convert_checkpoint(args->source, args->out, options);
    const auto& loop = config["loop"];
    std::cout << "wrote " << args->out << ": " << loop["anchor_layers"] << " anchor + " << loop["loop_layers"] << " loop layers x "
              << loop["iterations"] << " iterations, " << config["parameters"] << " parameters (source " << config["source"]["parameters"] << ")"
              << (spec.heads ? (config["heads_trained"].get<bool>() ? ", trained heads" : ", untrained heads") : ", no heads") << "\n";
    return 0;
  };
}

}  // namespace loopvla::cli
