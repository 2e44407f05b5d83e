#include <algorithm>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli/commands.h"
#include "cli/conversion_flags.h"
#include "cli/flag_lists.h"
#include "graph/text_format.h"
#include "importer/checkpoint.h"
#include "importer/model_loader.h"
#include "interpreter/interpreter.h"
#include "interpreter/model_inputs.h"
#include "passes/pass_manager.h"
#include "pipeline/convert.h"
#include "pipeline/policy_prompt.h"
#include "runtime/error.h"
#include "runtime/io/tensor_io.h"

namespace loopvla::cli {
namespace {

std::string join(const std::vector<float>& values) {
  std::ostringstream out;
  out.precision(4);
  for (size_t i = 0; i < values.size(); ++i) out << (i ? " " : "") << values[i];
  return out.str();
}

// One line per halting quantity, for loop models.
void print_halting_summary(const std::map<std::string, HostTensor>& outputs) {
  const auto s = outputs.find("halting_s"), p = outputs.find("halting_p"), r = outputs.find("remaining");
  const auto run = outputs.find("iterations_run"), selected = outputs.find("selected_iteration");
  if (s == outputs.end() || p == outputs.end() || r == outputs.end() || run == outputs.end() || selected == outputs.end()) return;
  std::cout << "  halting s " << join(s->second.f32) << "\n  halting p " << join(p->second.f32) << "\n  remaining " << join(r->second.f32)
            << "\n  iterations run " << run->second.i64.at(0) << ", selected iteration " << selected->second.i64.at(0) << "\n";
}

}  // namespace

Command add_run(CLI::App& app) {
  struct Args {
    std::string model, inputs, tokens, instruction, assets, out, outputs, mark, recipe, kernels = "fast";
    std::vector<std::string> images;
    int threads = 0;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("run", "Run a model on inputs with the reference interpreter");
  sub->add_option("MODEL", args->model, "HF checkpoint directory or a model file loopvla wrote")->required();
  sub->add_option("--inputs", args->inputs, "safetensors file of named inputs (input_ids, position_ids, ...)");
  sub->add_option("--tokens", args->tokens, "shortcut for input_ids: comma-separated token ids");
  sub->add_option("--instruction", args->instruction,
                  "shortcut for input_ids: the Qwen3-VL prompt of this text (UTF-8), one vision block per --image, then a loop "
                  "model's placeholders");
  sub->add_option("--image", args->images, "a camera frame (PNG/JPEG), preprocessed into pixel_values and image_grid_thw; repeatable");
  sub->add_option("--assets", args->assets,
                  "Hugging Face model directory with tokenizer.json and preprocessor_config.json for --instruction and --image "
                  "(default: MODEL's own: a directory's files, or those a converted model carries)");
  sub->add_option("-o,--output", args->out, "safetensors file for the outputs")->required();
  sub->add_option("--outputs", args->outputs, "comma-separated outputs to keep (default: all)");
  sub->add_option("--mark", args->mark, "'all': also write every layer's output, named by layer");
  sub->add_option("--kernels", args->kernels, "fast | reference (the scalar oracle)")->capture_default_str();
  sub->add_option("--recipe", args->recipe, "halting recipe for loop models: fixed:K | optimal | adaptive:THETA | remaining:TAU");
  sub->add_option("--threads", args->threads, "kernel threads (default: the online cores; results do not depend on it)")->check(CLI::NonNegativeNumber);
  return [args] {
    if (!args->inputs.empty() + !args->tokens.empty() + !args->instruction.empty() != 1) {
      throw InputError("give exactly one of --inputs, --tokens and --instruction");
    }
    if (!args->mark.empty() && args->mark != "all") throw InputError("--mark accepts only 'all'");
    if (args->kernels != "fast" && args->kernels != "reference") throw InputError("--kernels must be fast or reference");
    const PolicyAssets assets = policy_assets(args->model, args->assets);
    std::map<std::string, HostTensor> inputs;
    if (!args->inputs.empty()) {
      inputs = read_tensor_file(args->inputs);
    } else if (!args->tokens.empty()) {
      const auto tokens = parse_int_list(args->tokens, "--tokens");
      inputs["input_ids"] = HostTensor::ints({static_cast<int64_t>(tokens.size())}, tokens);
    }
    if (!args->images.empty()) {
      if (inputs.count("pixel_values") || inputs.count("visual_embeds")) throw InputError("--image: the --inputs file already holds image inputs");
      for (auto& [name, t] : image_file_inputs(assets, args->images)) inputs[name] = std::move(t);
    }
    // An HF checkpoint's vision tower is built for the images given (image_grid_thw).
    LoadOptions load;
    if (inputs.count("pixel_values")) load.image_grids = image_grids_of(inputs);
    if (inputs.count("pixel_values") && load.image_grids.empty()) throw InputError("pixel_values needs image_grid_thw [images, 3]");
    const Graph graph = load_graph(args->model, load);
    if (!args->instruction.empty()) {
      const auto grids = inputs.find("image_grid_thw");
      inputs["input_ids"] = instruction_input_ids(graph, assets, args->instruction, grids == inputs.end() ? nullptr : &grids->second);
    }
    complete_inputs(graph, inputs);
    RunOptions options;
    options.mode = args->kernels == "fast" ? kernels::Mode::kFast : kernels::Mode::kReference;
    options.mark_all = args->mark == "all";
    options.recipe = args->recipe;
    auto outputs = Interpreter(graph, args->threads).run(inputs, options);
    add_starvla_outputs(assets, outputs);
    if (!args->instruction.empty()) outputs["input_ids"] = inputs.at("input_ids");  // the prompt as tokenized
    if (!args->outputs.empty()) {
      std::map<std::string, HostTensor> kept;
      for (const auto& name : split_list(args->outputs)) {
        const auto it = outputs.find(name);
        if (it == outputs.end()) throw InputError("--outputs: the model has no output '" + name + "'");
        kept[name] = std::move(it->second);
      }
      if (options.mark_all) {
        for (auto& [name, t] : outputs) if (name.rfind("layers.", 0) == 0) kept[name] = std::move(t);
      }
      outputs = std::move(kept);
    }
    write_tensor_file(args->out, outputs, {{"loopvla.source", args->model}});
    std::cout << "wrote " << args->out << " (" << outputs.size() << " tensors)\n";
    print_halting_summary(outputs);
    return 0;
  };
}

Command add_print(CLI::App& app) {
  struct Args {
    std::string model, passes, print_after;
    ConversionFlags conversion;
    bool time_passes = false;
  };
  auto args = std::make_shared<Args>();
  CLI::App* sub = app.add_subcommand("print", "Print a model's graph in the IR text form");
  sub->add_option("MODEL", args->model, "HF checkpoint directory or a model file loopvla wrote")->required();
  sub->add_option("--passes", args->passes,
                  "comma-separated passes to run first (any registered pass, or a pipeline: convert, optimize); "
                  "the conversion passes read the convert flags below and need an HF directory");
  sub->add_option("--print-after", args->print_after, "dump the graph after these passes (or 'all')");
  sub->add_flag("--time-passes", args->time_passes, "report each pass's time");
  add_conversion_flags(sub, args->conversion);
  return [args] {
    const std::vector<std::string> names = expand_pass_list(args->passes);
    const PassManager manager(names);
    PassOptions options;
    for (const auto& name : split_list(args->print_after)) {
      if (name != "all") find_pass(name);
      options.print_after.insert(name);
    }
    options.time_passes = args->time_passes;
    options.log = &std::cout;
    LoadOptions load;  // an HF checkpoint's tower for convert's --image-grid, as convert builds it
    load.image_grids = conversion_options(args->conversion).image_grids;
    Graph graph = load_graph(args->model, load);
    PassContext context;
    const bool converts = std::any_of(names.begin(), names.end(), [](const std::string& n) {
      return n == "truncate" || n == "loopify" || n == "attach_heads";
    });
    if (converts && std::filesystem::is_directory(args->model)) {
      context = conversion_context(open_hf_checkpoint(args->model), conversion_options(args->conversion));
    }
    manager.run(graph, options, context);
    std::cout << print_graph(graph);
    return 0;
  };
}

}  // namespace loopvla::cli
