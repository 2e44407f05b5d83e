// Interpreter throughput: tokens/s of one 256-token forward of the `small` synth model (BF16),
// fast kernels vs the scalar reference, measured in the same process; prints the ratio.
//   bench_interpreter [--benchmark_repetitions=N ...]
#include <benchmark/benchmark.h>

#include <filesystem>
#include <iostream>

#include "interpreter/model_inputs.h"
#include "importer/model_loader.h"
#include "pipeline/synth.h"
#include "interpreter/interpreter.h"
#include "runtime/random.h"

namespace {

using namespace loopvla;

constexpr int64_t kTokens = 256;

struct Fixture {
  Graph graph;
  std::map<std::string, HostTensor> inputs;
};

Fixture& fixture() {
  static Fixture f = [] {
    const std::string dir = (std::filesystem::temp_directory_path() / "loopvla-bench-small").string();
    if (!std::filesystem::exists(dir + "/config.json")) write_synthetic_checkpoint(synth_preset_config("small"), {DType::kBF16, 1}, dir);
    Fixture out{load_graph(dir), {}};
    SplitMix64 rng(7);
    std::vector<int64_t> ids(kTokens);
    for (auto& id : ids) id = static_cast<int64_t>(rng.next() % 1000);
    out.inputs["input_ids"] = HostTensor::ints({kTokens}, ids);
    complete_inputs(out.graph, out.inputs);
    return out;
  }();
  return f;
}

void forward(benchmark::State& state, kernels::Mode mode) {
  Fixture& f = fixture();
  const Interpreter interp(f.graph);
  RunOptions options;
  options.mode = mode;
  for (auto _ : state) benchmark::DoNotOptimize(interp.run(f.inputs, options));
  state.counters["tokens/s"] = benchmark::Counter(static_cast<double>(kTokens), benchmark::Counter::kIsIterationInvariantRate);
}

void BM_ForwardFast(benchmark::State& state) { forward(state, kernels::Mode::kFast); }
void BM_ForwardReference(benchmark::State& state) { forward(state, kernels::Mode::kReference); }
BENCHMARK(BM_ForwardFast)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_ForwardReference)->Unit(benchmark::kMillisecond)->Iterations(2);

// Prints fast/reference from the medians of the runs above.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const Run& r : runs) {
      if (r.run_type == Run::RT_Aggregate && r.aggregate_name != "median") continue;
      (r.benchmark_name().find("Fast") != std::string::npos ? fast_ : reference_) = r.GetAdjustedRealTime();
    }
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    if (fast_ > 0 && reference_ > 0) {
      std::cout << "small model, " << kTokens << "-token forward: fast " << fast_ << " ms, reference " << reference_
                << " ms, speed-up " << reference_ / fast_ << "x\n";
    }
  }

 private:
  double fast_ = 0, reference_ = 0;
};

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  return 0;
}
