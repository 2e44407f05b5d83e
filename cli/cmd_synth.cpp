#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "pipeline/synth.h"
#include "runtime/error.h"

namespace loopvla::cli {

Command add_synth(CLI::App& app) {
  struct Args {
    std::string preset;
    std::string arch;
    std::string dtype = "bf16";
    uint64_t seed = 0;
    int64_t layers = 0;
    std::string out;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("synth", "Write an HF checkpoint with seeded random weights");
  sub->add_option("--preset", args->preset, "tiny | small | qwen3-vl-2b")->required();
  sub->add_option("--arch", args->arch, "Override the architecture: qwen3 | qwen2 | llama | qwen3-vl");
  sub->add_option("--dtype", args->dtype, "bf16 | f16 | f32")->capture_default_str();
  sub->add_option("--seed", args->seed, "Random seed")->capture_default_str();
  sub->add_option("--layers", args->layers, "Decoder layers (default: the preset's; other shapes unchanged)")->check(CLI::PositiveNumber);
  sub->add_option("-o,--output", args->out, "Output checkpoint directory")->required();
  return [args] {
    const std::map<std::string, DType> dtypes = {{"bf16", DType::kBF16}, {"f16", DType::kF16}, {"f32", DType::kF32}};
    const auto dtype = dtypes.find(args->dtype);
    if (dtype == dtypes.end()) throw InputError("--dtype '" + args->dtype + "' is not one of bf16, f16, f32");
    const ModelConfig config = synth_preset_config(args->preset, args->arch, args->layers);
    write_synthetic_checkpoint(config, SynthOptions{dtype->second, args->seed}, args->out);
    std::cout << "wrote " << args->out << " (" << args->preset << ", " << architecture_name(config.decoder.architecture)
              << ", " << config.decoder.num_layers << " layers, " << args->dtype << ", seed " << args->seed << ")\n";
    return 0;
  };
}

}  // namespace loopvla::cli
