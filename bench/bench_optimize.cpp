// Interpreter time per control step of the `small` loop model (2 anchors + 3 shared layers x 6,
// optimal recipe: all 6 iterations) for none / default / default+int8 / default+int4, and the
// planned arena bytes, printed as ratios against "none" measured in the same process.
#include <benchmark/benchmark.h>

#include <filesystem>
#include <iostream>
#include <map>

#include "interpreter/model_inputs.h"
#include "pipeline/convert.h"
#include "importer/model_loader.h"
#include "pipeline/optimize.h"
#include "pipeline/synth.h"
#include "passes/memory_plan.h"
#include "interpreter/interpreter.h"
#include "runtime/random.h"

namespace {

using namespace loopvla;

struct Variant {
  Graph graph;
  std::map<std::string, HostTensor> inputs;
  int64_t arena = 0;
};

std::map<std::string, Variant>& variants() {
  static std::map<std::string, Variant> v = [] {
    const std::string dir = (std::filesystem::temp_directory_path() / "loopvla-bench-optimize").string();
    std::filesystem::create_directories(dir);
    write_synthetic_checkpoint(synth_preset_config("small"), {DType::kBF16, 1}, dir + "/hf");
    ConvertOptions c;
    c.spec.anchor_layers = 2;
    c.spec.loop_layers = 3;
    c.spec.iterations = 6;
    convert_checkpoint(dir + "/hf", dir + "/none.safetensors", c);
    for (const auto& [name, quant] : std::vector<std::pair<std::string, std::string>>{{"default", "none"}, {"int8", "int8"}, {"int4", "int4:g32"}}) {
      OptimizeOptions o;
      parse_quantize_flag(quant, o.quantize);
      optimize_model(dir + "/none.safetensors", dir + "/" + name + ".safetensors", o);
    }
    std::map<std::string, Variant> out;
    SplitMix64 rng(3);
    std::vector<int64_t> ids;
    for (int i = 0; i < 245; ++i) ids.push_back(static_cast<int64_t>(rng.next() % 1000));
    ids.insert(ids.end(), 8, 1022);
    ids.insert(ids.end(), 3, 1023);
    for (const char* name : {"none", "default", "int8", "int4"}) {
      Variant var{load_graph(dir + "/" + name + ".safetensors"), {}, 0};
      var.inputs["input_ids"] = HostTensor::ints({static_cast<int64_t>(ids.size())}, ids);
      complete_inputs(var.graph, var.inputs);
      var.arena = plan_memory(var.graph, static_cast<int64_t>(ids.size())).arena_bytes;
      out.emplace(name, std::move(var));
    }
    return out;
  }();
  return v;
}

void step(benchmark::State& state, const char* name) {
  const Variant& v = variants().at(name);
  const Interpreter interp(v.graph);
  RunOptions o;
  o.recipe = "optimal";
  for (auto _ : state) benchmark::DoNotOptimize(interp.run(v.inputs, o));
  state.counters["arena_MB"] = static_cast<double>(v.arena) / 1e6;
}

BENCHMARK_CAPTURE(step, none, "none")->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK_CAPTURE(step, default, "default")->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK_CAPTURE(step, int8, "int8")->Unit(benchmark::kMillisecond)->MinTime(1.0);
BENCHMARK_CAPTURE(step, int4, "int4")->Unit(benchmark::kMillisecond)->MinTime(1.0);

class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const Run& r : runs) {
      const std::string name = r.benchmark_name();
      times_[name.substr(0, name.find("/min_time"))] = r.GetAdjustedRealTime();
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    const double base = times_["step/none"];
    const double arena = static_cast<double>(variants().at("none").arena);
    for (const char* name : {"none", "default", "int8", "int4"}) {
      std::cout << name << ": time x" << times_[std::string("step/") + name] / base << " of none, arena x"
                << static_cast<double>(variants().at(name).arena) / arena << " of none\n";
    }
  }

 private:
  std::map<std::string, double> times_;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  return 0;
}
