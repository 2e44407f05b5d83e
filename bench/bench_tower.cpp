// In-process timing of the Qwen3-VL vision tower (the interpreter), without the load: a model
// directory run on an inputs file with images (pixel_values, image_grid_thw, input_ids) and on a
// text-only inputs file of the same length; each timed after one warm-up, medians. The tower's
// time is the difference (the decoder does the same work in both). Prints one JSON line. The
// graph gets optimize's default passes; bf16: also cast_bf16, as `optimize --precision bf16` (every
// BF16 linear weight, the tower's included, runs the bf16 GEMM).
//   bench_tower MODEL_DIR IMAGES.safetensors TEXT.safetensors [RUNS] [THREADS] [f32|bf16]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "importer/model_loader.h"
#include "interpreter/interpreter.h"
#include "interpreter/model_inputs.h"
#include "passes/pass_manager.h"
#include "runtime/io/tensor_io.h"
#include "runtime/positions.h"

namespace {

using namespace loopvla;

double median_seconds(Graph graph, std::map<std::string, HostTensor> inputs, int runs, int threads, bool bf16) {
  std::vector<std::string> passes = default_optimization_passes();  // what `optimize` runs
  if (bf16) passes.push_back("cast_bf16");
  PassManager(passes).run(graph, PassOptions{});
  complete_inputs(graph, inputs);
  const Interpreter interpreter(graph, threads);
  RunOptions options;
  std::vector<double> times;
  for (int r = 0; r <= runs; ++r) {
    const auto start = std::chrono::steady_clock::now();
    interpreter.run(inputs, options);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (r > 0) times.push_back(s);  // the first run warms up
  }
  std::sort(times.begin(), times.end());
  return times[times.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: bench_tower MODEL_DIR IMAGES.safetensors TEXT.safetensors [RUNS] [THREADS] [f32|bf16]\n");
    return 2;
  }
  const int runs = argc > 4 ? std::atoi(argv[4]) : 3, threads = argc > 5 ? std::atoi(argv[5]) : 0;
  const bool bf16 = argc > 6 && std::string(argv[6]) == "bf16";
  const auto images = read_tensor_file(argv[2]);
  LoadOptions with_tower;
  with_tower.image_grids = image_grids_of(images);
  const double with_images = median_seconds(load_graph(argv[1], with_tower), images, runs, threads, bf16);
  const double text_only = median_seconds(load_graph(argv[1]), read_tensor_file(argv[3]), runs, threads, bf16);
  std::printf("{\"with_images_s\": %.4f, \"text_only_s\": %.4f, \"tower_s\": %.4f}\n", with_images, text_only, with_images - text_only);
  return 0;
}
