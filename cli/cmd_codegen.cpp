#include <filesystem>
#include <fstream>
#include <sstream>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "codegen/codegen.h"
#include "importer/model_loader.h"
#include "pipeline/client_resize.h"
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
                  "vision models: the camera frames' WxH that policy_step preprocesses (default: the tower's grid size, when smart_resize keeps it)");
  sub->add_option("--views", args.views, "vision models: camera frames per step (default: the images of the tower's grids)")->check(CLI::PositiveNumber);
  sub->add_option("--assets", args.assets,
                  "vision models: Hugging Face model directory with preprocessor_config.json (default: MODEL when it is a directory); "
                  "without it the runtime takes pixel_values only");
}

// The frames policy_step takes, or none: a model without a tower, or no preprocessor config.
std::optional<codegen::FrameInput> frame_input(const Graph& graph, CodegenArgs& args) {
  const std::vector<int64_t> grids = codegen::image_grids_of(graph);
  const bool asked = !args.image_size.empty() || args.views > 0;
  if (args.assets.empty() && std::filesystem::is_directory(args.model) && !grids.empty()) args.assets = args.model;
  if (grids.empty() && !asked && args.assets.empty()) return std::nullopt;
  if (args.assets.empty()) {
    if (!asked) return std::nullopt;
    throw InputError("--image-size / --views need --assets DIR holding the model's preprocessor_config.json (the image processor's parameters)");
  }
  codegen::FrameInput f;
  const std::string config = (std::filesystem::path(args.assets) / "preprocessor_config.json").string();
  f.config = read_preprocessor_config(args.assets);
  std::ifstream text(config, std::ios::binary);
  std::ostringstream json;
  json << text.rdbuf();
  f.config_json = json.str();
  f.views = args.views > 0 ? args.views : static_cast<int64_t>(grids.size() / 3);
  if (!args.image_size.empty()) {
    try {
      parse_resize_spec(args.image_size, f.width, f.height);
    } catch (const InputError&) {
      throw InputError("--image-size must be WIDTHxHEIGHT with sides in 1..16384 (e.g. 256x256), got '" + args.image_size + "'");
    }
  } else if (!grids.empty()) {
    f.height = grids[1] * f.config.patch_size;  // the first view's preprocessed size; check_frame_input checks the rest
    f.width = grids[2] * f.config.patch_size;
  }
  codegen::check_frame_input(graph, f);
  return f;
}

codegen::CodegenReport generate(CodegenArgs& args) {
  Graph graph = load_graph(args.model);
  codegen::CodegenOptions options{args.max_seq_len, std::filesystem::path(args.model).filename().string(), frame_input(graph, args)};
  const auto report = codegen::generate_project(graph, args.out, options);
  std::cout << "wrote " << args.out << ": model.cpp, policy.h, CMakeLists.txt, runtime/ (" << report.files << " files), weights.bin ("
            << report.weights_bytes << " bytes); sequence length up to " << report.max_seq_len;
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
