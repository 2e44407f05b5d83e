#include <filesystem>
#include <fstream>
#include <sstream>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "codegen/codegen.h"
#include "importer/model_loader.h"
#include "pipeline/client_resize.h"
#include "pipeline/policy_prompt.h"
#include "pipeline/preprocess.h"
#include "runtime/error.h"

namespace loopvla::cli {
namespace {

struct CodegenArgs {
  std::string model, out, image_size, assets;
  int64_t max_seq_len = 0;
  int64_t views = 0;
};

void add_codegen_options(CLI::App* sub, CodegenArgs& args) {
  sub->add_option("MODEL", args.model, "a model file loopvla wrote (loop-form or optimized), or an HF checkpoint directory")->required();
  sub->add_option("-o,--output", args.out, "project directory to write")->required();
  sub->add_option("--max-seq-len", args.max_seq_len, "largest sequence length the runtime accepts (default: the graph's bound, at most 1024)");
  sub->add_option("--image-size", args.image_size,
                  "vision models: the camera frames' WxH that policy_step preprocesses (default: a StarVLA policy's frame size, else the tower's grid size)");
  sub->add_option("--views", args.views, "vision models: camera frames per step (default: a StarVLA policy's frame.views, else the images of the tower's grids)")->check(CLI::PositiveNumber);
  sub->add_option("--assets", args.assets,
                  "Hugging Face model directory whose tokenizer.json and preprocessor_config.json the runtime is built with (default: MODEL's "
                  "own: a directory's files or the assets a model file carries); without a tokenizer the runtime takes input_ids only, without "
                  "a preprocessor config pixel_values only");
}

// The frames policy_step takes, or none: a model without a tower, or no preprocessor config.
// The config is the assets' (--assets DIR, else MODEL's own: an HF directory's file or the model
// file's loopvla.asset.preprocessor_config.json); a StarVLA policy's frame size and views default
// to its loopvla.config starvla.frame.
std::optional<codegen::FrameInput> frame_input(const Graph& graph, const CodegenArgs& args, const PolicyAssets& assets) {
  const std::vector<int64_t> grids = codegen::image_grids_of(graph);
  const bool asked = !args.image_size.empty() || args.views > 0;
  const auto config = assets.files.find("preprocessor_config.json");
  if (grids.empty() && !asked) return std::nullopt;
  if (config == assets.files.end()) {
    if (!asked) return std::nullopt;
    throw InputError("--image-size / --views need the model's preprocessor_config.json (the image processor's parameters): give --assets DIR, " +
                     assets.origin + " has none");
  }
  codegen::FrameInput f;
  f.config = parse_preprocessor_config(config->second, assets.origin + ": preprocessor_config.json");
  f.config_json = config->second;
  const nlohmann::json frame = assets.starvla.is_object() ? assets.starvla.value("frame", nlohmann::json()) : nlohmann::json();
  f.views = args.views > 0 ? args.views : frame.is_object() ? frame.at("views").get<int64_t>() : static_cast<int64_t>(grids.size() / 3);
  if (!args.image_size.empty()) {
    parse_resize_spec(args.image_size, f.width, f.height, "--image-size");
  } else if (frame.is_object()) {
    f.width = frame.at("width").get<int64_t>();  // the frames the run was trained on (the client sends these)
    f.height = frame.at("height").get<int64_t>();
  } else if (!grids.empty()) {
    f.height = grids[1] * f.config.patch_size;  // the first view's preprocessed size; check_frame_input checks the rest
    f.width = grids[2] * f.config.patch_size;
  }
  codegen::check_frame_input(graph, f);
  return f;
}

// Words in, for a model whose assets hold tokenizer.json and whose graph takes input_ids: the
// tokenizer and, for a StarVLA policy, its prompt rule and action statistics.
std::optional<codegen::InstructionInput> instruction_input(const Graph& graph, const PolicyAssets& assets) {
  const auto tokenizer = assets.files.find("tokenizer.json");
  if (tokenizer == assets.files.end() || !codegen::graph_has_input(graph, "input_ids")) return std::nullopt;
  codegen::InstructionInput in;
  in.tokenizer_json = tokenizer->second;
  if (!assets.starvla.is_object()) return in;
  const nlohmann::json& prompt = assets.starvla.at("prompt");
  in.prompt_template = prompt.at("cot_prompt").get<std::string>();
  in.instruction_suffix = prompt.at("instruction_suffix").get<std::string>();
  if (assets.starvla.value("unnormalize", "") == "libero_min_max") {
    const nlohmann::json& stats = assets.starvla.at("action_statistics");
    in.statistics = codegen::ActionStatistics{stats.at("min").get<std::vector<double>>(), stats.at("max").get<std::vector<double>>(),
                                              stats.at("mask").get<std::vector<bool>>()};
  }
  return in;
}

codegen::CodegenReport generate(CodegenArgs& args) {
  Graph graph = load_graph(args.model);
  const PolicyAssets assets = policy_assets(args.model, args.assets);
  codegen::CodegenOptions options{args.max_seq_len, std::filesystem::path(args.model).filename().string(), frame_input(graph, args, assets),
                                  instruction_input(graph, assets)};
  const auto report = codegen::generate_project(graph, args.out, options);
  std::cout << "wrote " << args.out << ": model.cpp, policy.h, CMakeLists.txt, runtime/ (" << report.files << " files), weights.bin ("
            << report.weights_bytes << " bytes); sequence length up to " << report.max_seq_len;
  if (options.instruction) std::cout << "; instruction (tokenizer.json)" << (options.instruction->statistics ? ", un-normalized actions" : "");
  if (options.frames) {
    std::cout << "; frames " << options.frames->views << " x " << options.frames->width << "x" << options.frames->height << " RGB";
  }
  std::cout << "\n";
  return report;
}

}  // namespace

Command add_codegen(CLI::App& app) {
  auto args = std::make_shared<CodegenArgs>();
  CLI::App* sub = app.add_subcommand("codegen", "Generate a specialized C++ runtime project (source, packed weights, CMake) for a model");
  add_codegen_options(sub, *args);
  return [args] {
    generate(*args);
    return 0;
  };
}

Command add_build(CLI::App& app) {
  auto args = std::make_shared<CodegenArgs>();
  CLI::App* sub = app.add_subcommand("build", "codegen, then build the project: DIR/build/policy and DIR/build/libpolicy.a");
  add_codegen_options(sub, *args);
  return [args] {
    generate(*args);
    codegen::build_project(args->out);
    std::cout << "built " << codegen::built_policy_program(args->out) << " and " << args->out << "/build/libpolicy.a\n";
    return 0;
  };
}

}  // namespace loopvla::cli
