#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "codegen/codegen.h"
#include "pipeline/preprocess.h"
#include "runtime/io/atomic_file.h"
#include "runtime/error.h"
#include "verify/verify.h"

namespace loopvla::cli {

Command add_verify(CLI::App& app) {
  struct Args {
    std::string a, b, json, check_stat = "elementwise", mark, assets;
    VerifyOptions options;
  };
  auto args = std::make_shared<Args>();
  VerifyOptions& o = args->options;
  CLI::App* sub = app.add_subcommand("verify", "Prove two stages of a model compute the same numbers (exit 0 pass, 1 fail, 2 unusable)");
  sub->add_option("A", args->a, "reference side: HF directory, loopvla model file, or built generated runtime directory")->required();
  sub->add_option("B", args->b, "compared side: HF directory, loopvla model file, or built generated runtime directory")->required();
  sub->add_option("--inputs", o.inputs_path, "safetensors file of inputs");
  sub->add_flag("--random-inputs", o.random_inputs, "seeded random inputs valid for both models (saved for replay)");
  sub->add_option("--seed", o.seed, "seed of the random inputs")->capture_default_str();
  sub->add_option("--seq-len", o.seq_len, "prompt tokens of the random inputs")->capture_default_str();
  sub->add_option("--save-inputs", o.save_inputs, "where to save the random inputs");
  sub->add_option("--atol", o.tolerance.atol, "absolute tolerance")->capture_default_str();
  sub->add_option("--rtol", o.tolerance.rtol, "relative tolerance")->capture_default_str();
  sub->add_option("--check-stat", args->check_stat, "elementwise | max | mean | quantile:Q")->capture_default_str();
  sub->add_option("--mark", args->mark, "'all': compare every layer (and loop iteration), naming the first divergence");
  sub->add_flag("--fail-fast", o.fail_fast, "stop at the first divergent layer");
  sub->add_option("--json", args->json, "write the report as JSON");
  sub->add_option("--plot", o.plot_dir, "write PNG charts of the error per layer and per iteration");
  sub->add_option("--threads", o.threads, "kernel threads of each side, interpreter or generated runtime (default: the CPUs this process may run on; results do not depend on it)")->check(CLI::NonNegativeNumber);
  sub->add_option("--recipe", o.recipe, "halting recipe for both models: fixed:K | optimal | adaptive:THETA");
  sub->add_option("--assets", args->assets,
                  "directory with the preprocessor_config.json that turns the inputs' camera frames into a model's pixel_values "
                  "(default: a generated runtime side's own)");
  return [args] {
    VerifyOptions& opts = args->options;
    if (!args->mark.empty() && args->mark != "all") throw InputError("--mark accepts only 'all'");
    if (!(opts.tolerance.atol >= 0) || !(opts.tolerance.rtol >= 0)) throw InputError("--atol and --rtol must be non-negative");
    opts.mark_all = args->mark == "all";
    // A generated runtime preprocesses frames with the parameters it was generated with; the model side uses the same.
    for (const std::string& side : {args->b, args->a}) {
      if (args->assets.empty() && codegen::is_generated_project(side) && std::filesystem::exists(std::filesystem::path(side) / "preprocessor_config.json")) {
        args->assets = side;
      }
    }
    if (!args->assets.empty()) opts.preprocessor = read_preprocessor_config(args->assets);
    opts.tolerance = Tolerance::parse_stat(opts.tolerance, args->check_stat);
    const VerifyResult result = verify_models(args->a, args->b, opts);
    std::cout << result.text;
    if (!args->json.empty()) write_text_file(args->json, result.report.dump(2) + "\n");
    return result.passed ? 0 : 1;
  };
}

}  // namespace loopvla::cli
