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

// inputs["frames"] (integers [views, H, W, 3]) -> pixel_values and image_grid_thw, as the
// generated runtime's preprocessing computes them.
void preprocess_frames(std::map<std::string, HostTensor>& inputs, const PreprocessorConfig* config, const std::string& model) {
  const auto it = inputs.find("frames");
  if (it == inputs.end() || inputs.count("pixel_values")) return;
  if (config == nullptr) {
    throw InputError("the inputs hold camera frames; running them on " + model +
                     " needs the image processor's parameters (a generated runtime with preprocessor_config.json on the other side, or --assets DIR)");
  }
  const HostTensor& f = it->second;
  if (f.dtype != DType::kI64 || f.shape.size() != 4 || f.shape[3] != 3) throw InputError("input 'frames' must be integers [views, height, width, 3] (RGB), not " + shape_string(f.shape));
  std::vector<RgbImage> images(static_cast<size_t>(f.shape[0]));
  const size_t frame = static_cast<size_t>(f.shape[1] * f.shape[2] * 3);
  for (size_t v = 0; v < images.size(); ++v) {
    images[v].height = f.shape[1];
    images[v].width = f.shape[2];
    images[v].pixels.resize(frame);
    for (size_t i = 0; i < frame; ++i) {
      const int64_t level = f.i64[v * frame + i];
      if (level < 0 || level > 255) throw InputError("input 'frames' value " + std::to_string(level) + " at element " + std::to_string(v * frame + i) + " is outside 0..255");
      images[v].pixels[i] = static_cast<uint8_t>(level);
    }
  }
  PreprocessedImages p = preprocess_images(*config, images);
  const int64_t rows = p.rows(), views = f.shape[0];
  inputs["pixel_values"] = HostTensor::floats({rows, p.row_size}, std::move(p.pixel_values));
  if (!inputs.count("image_grid_thw")) inputs["image_grid_thw"] = HostTensor::ints({views, 3}, std::move(p.grid_thw));
  inputs.erase("frames");
}

}  // namespace

Stage::Stage(const std::string& path, const std::vector<ImageGrid>& image_grids) : path_(path) {
  if (fs::is_directory(path) && codegen::is_generated_project(path)) {
    program_ = codegen::built_policy_program(path);
    if (program_.empty()) throw InputError(path + " is a generated runtime that has not been built (run `loopvla build`, or cmake in " + path + "/build)");
    return;
  }
  LoadOptions load;
  load.image_grids = image_grids;
  graph_.emplace(load_graph(path, load));
}

Interpreter::Traced Stage::run(std::map<std::string, HostTensor> inputs, const RunOptions& options, const PreprocessorConfig* preprocessor) const {
  if (graph_) {
    preprocess_frames(inputs, preprocessor, path_);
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
