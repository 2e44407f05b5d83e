#include "verify/stage.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "codegen/codegen.h"
#include "importer/model_loader.h"
#include "interpreter/model_inputs.h"
#include "runtime/error.h"
#include "runtime/io/tensor_io.h"

namespace loopvla {
namespace fs = std::filesystem;
namespace {

// A scratch directory removed when the run ends.
struct TempDir {
  fs::path path = fs::temp_directory_path() / ("loopvla-verify-runtime-" + std::to_string(getpid()));
  TempDir() { fs::create_directories(path); }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

}  // namespace

Stage::Stage(const std::string& path) : path_(path) {
  if (fs::is_directory(path) && codegen::is_generated_project(path)) {
    program_ = codegen::built_policy_program(path);
    if (program_.empty()) throw InputError(path + " is a generated runtime that has not been built (run `loopvla build`, or cmake in " + path + "/build)");
    return;
  }
  graph_.emplace(load_graph(path));
}

Interpreter::Traced Stage::run(std::map<std::string, HostTensor> inputs, const RunOptions& options) const {
  if (graph_) {
    complete_inputs(*graph_, inputs);
    return Interpreter(*graph_, options.threads).run_traced(inputs, options);
  }
  const TempDir temp;
  const std::string in = (temp.path / "inputs.safetensors").string(), out = (temp.path / "outputs.safetensors").string();
  const std::string log = (temp.path / "policy.log").string();
  write_tensor_file(in, inputs);
  const std::string command = codegen::policy_command(program_, in, out, options.recipe, options.threads, log);
  if (std::system(command.c_str()) != 0) {
    std::ifstream text(log);
    std::stringstream said;
    said << text.rdbuf();
    throw InputError(program_ + " failed: " + said.str());
  }
  Interpreter::Traced traced;
  traced.outputs = read_tensor_file(out);
  return traced;
}

}  // namespace loopvla
