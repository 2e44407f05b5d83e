#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "pipeline/optimize.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_optimize(CLI::App& app) {
  struct Args {
    std::string in, out, quantize = "none", print_after;
    bool time_passes = false;
    OptimizeOptions options;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("optimize", "Fuse and quantize a loop-form model");
  sub->add_option("IN", args->in, "loop-form .safetensors")->required();
  sub->add_option("-o,--output", args->out, "optimized .safetensors to write")->required();
  sub->add_option("--passes", args->options.passes, "default | none | comma-separated passes (fuse_qkv, fuse_gate_up, fold_norm_gamma, fuse_add_rms_norm, fold_constants, cse, dce)")->capture_default_str();
  sub->add_option("--quantize", args->quantize, "none | int8 | int4:gG (G = 32, 64, 128)")->capture_default_str();
  sub->add_option("--precision", args->options.precision, "f32 | bf16 (decoder-layer linears: bf16 weights and GEMM inputs, f32 accumulation)")
      ->capture_default_str()
      ->check(CLI::IsMember({"f32", "bf16"}));
  sub->add_option("--calibration", args->options.calibration, "int8 or int4: calibration inputs (safetensors: input_ids [samples, S]); codes and scales minimize each layer's output error");
  sub->add_flag("--quantize-tower", args->options.quantize.tower, "with --quantize: also the vision tower's linears (patch embedding, blocks, mergers)");
  sub->add_option("--keep-f32", args->options.quantize.keep_f32, "keep weights whose names contain PATTERN in float");
  sub->add_option("--print-after", args->print_after, "dump the graph after a pass (or 'all')");
  sub->add_flag("--time-passes", args->time_passes, "report each pass's time");
  sub->add_option("--plan-seq-len", args->options.plan_seq_len, "control-step length the memory plan is made for (default: the graph's bound, at most 256)");
  return [args] {
    parse_quantize_flag(args->quantize, args->options.quantize);
    if (!args->print_after.empty()) args->options.pass_options.print_after.insert(args->print_after);
    args->options.pass_options.time_passes = args->time_passes;
    args->options.pass_options.log = &std::cout;
    const auto config = optimize_model(args->in, args->out, args->options);
    std::cout << "wrote " << args->out << " (passes: " << config["optimize"]["passes"].dump() << ")\n";
    return 0;
  };
}

}  // namespace loopvla::cli
