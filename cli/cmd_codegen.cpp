#include <filesystem>
#include <iostream>
#include <memory>

#include "cli/commands.h"
#include "codegen/codegen.h"
#include "importer/model_loader.h"

namespace loopvla::cli {
namespace {

struct CodegenArgs {
  std::string model, out;
  int64_t max_seq_len = 0;
};

void add_codegen_options(CLI::App* sub, CodegenArgs& args) {
  sub->add_option("MODEL", args.model, "a model file loopvla wrote (loop-form or optimized), or an HF checkpoint directory")->required();
  sub->add_option("-o,--output", args.out, "project directory to write")->required();
  sub->add_option("--max-seq-len", args.max_seq_len, "largest sequence length the runtime accepts (default: the graph's bound, at most 1024)");
}

codegen::CodegenReport generate(const CodegenArgs& args) {
  const Graph graph = load_graph(args.model);
  const auto report = codegen::generate_project(graph, args.out, {args.max_seq_len, std::filesystem::path(args.model).filename().string()});
  std::cout << "wrote " << args.out << ": model.cpp, policy.h, CMakeLists.txt, runtime/ (" << report.files << " files), weights.bin ("
            << report.weights_bytes << " bytes); sequence length up to " << report.max_seq_len << "\n";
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
