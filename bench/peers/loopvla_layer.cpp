// The loopvla runner of bench/peers.sh: one decoder layer (plus the model's final RMSNorm) of a
// model on a given hidden state, timed in the interpreter.
//   bench_peer_loopvla MODEL --input X.f32 --seq S [--runs N] [--warmup W] [--threads T] [--output Y.f32]
// MODEL is an HF checkpoint directory or a model file loopvla wrote (convert / optimize), of one
// decoder layer. The graph is cut to that layer: the embedding is replaced by an input
// `hidden_in` [S, H] (read from X.f32, raw little-endian f32), the logits are dropped, and the
// output is `hidden_states` = final_norm(layer(x)). Prints one JSON line: median and every run's
// milliseconds, the thread count used, peak RSS (getrusage); writes the output as raw f32.
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "graph/ir.h"
#include "importer/model_loader.h"
#include "interpreter/interpreter.h"
#include "passes/pass_manager.h"

namespace {

using namespace loopvla;

struct Args {
  std::string model, input, output;
  int64_t seq = 0;
  int runs = 5, warmup = 1, threads = 0;
};

Args parse(int argc, char** argv) {
  Args a;
  if (argc < 2) throw std::runtime_error("usage: bench_peer_loopvla MODEL --input X.f32 --seq S [--runs N] [--warmup W] [--threads T] [--output Y.f32]");
  a.model = argv[1];
  for (int i = 2; i < argc; ++i) {
    const std::string flag = argv[i];
    if (i + 1 >= argc) throw std::runtime_error(flag + " needs a value");
    const std::string value = argv[++i];
    if (flag == "--input") a.input = value;
    else if (flag == "--output") a.output = value;
    else if (flag == "--seq") a.seq = std::stoll(value);
    else if (flag == "--runs") a.runs = std::stoi(value);
    else if (flag == "--warmup") a.warmup = std::stoi(value);
    else if (flag == "--threads") a.threads = std::stoi(value);
    else throw std::runtime_error("unknown flag " + flag);
  }
  if (a.input.empty() || a.seq < 1 || a.runs < 1) throw std::runtime_error("--input and --seq (>= 1) are required, --runs >= 1");
  return a;
}

// The embedding becomes the input `hidden_in`; only `hidden_states` stays an output; dead nodes
// and the embedding table go (so the interpreter neither converts nor holds it).
int64_t cut_to_layer(Graph& g) {
  int64_t hidden = 0;
  std::string table;
  for (ValueId id : g.top()) {
    Node& n = g.node(id);
    if (n.kind != OpKind::kEmbed) continue;
    if (!table.empty()) throw std::runtime_error("more than one embedding");
    table = attr_string(g.node(n.operands.at(0)), "name");
    hidden = n.type.dims.back();
    n.kind = OpKind::kInput;
    n.operands.clear();
    n.attrs = {{"name", std::string("hidden_in")}};
    n.name = "hidden_in";
  }
  if (table.empty()) throw std::runtime_error("the model has no embedding to replace");
  std::erase_if(g.outputs(), [](const auto& o) { return o.first != "hidden_states"; });
  if (g.outputs().size() != 1) throw std::runtime_error("the model has no hidden_states output");
  PassManager({"dce"}).run(g, PassOptions{});
  bool used = false;
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    used = used || (n.kind == OpKind::kWeight && attr_string(n, "name") == table);
  }
  if (!used) g.remove_weight(table);
  return hidden;
}

// The interpreter takes a thread count once it has a pool (issue 13); until then it runs on one.
template <typename I = Interpreter>
I make_interpreter(const Graph& g, int threads, int& used) {
  if constexpr (std::is_constructible_v<I, const Graph&, int>) {
    used = threads;
    return I(g, threads);
  } else {
    used = 1;
    return I(g);
  }
}

std::vector<float> read_floats(const std::string& path, size_t count) {
  std::ifstream in(path, std::ios::binary);
  std::vector<float> v(count);
  in.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(count * sizeof(float)));
  if (!in || in.peek() != EOF) throw std::runtime_error(path + ": expected exactly " + std::to_string(count) + " f32 values");
  return v;
}

}  // namespace

int main(int argc, char** argv) try {
  const Args a = parse(argc, argv);
  Graph graph = load_graph(a.model);
  const int64_t hidden = cut_to_layer(graph);

  std::map<std::string, HostTensor> inputs;
  for (ValueId id : graph.top()) {
    const Node& n = graph.node(id);
    if (n.kind != OpKind::kInput) continue;
    const std::string& name = attr_string(n, "name");
    if (name == "hidden_in") {
      inputs[name] = HostTensor::floats({a.seq, hidden}, read_floats(a.input, static_cast<size_t>(a.seq * hidden)));
    } else if (name == "position_ids") {
      // Plain positions 0..S-1 (for M-RoPE the same in every row: text-only, the 1-D RoPE).
      const int64_t rows = n.type.rank() == 2 ? n.type.dims[0] : 1;
      std::vector<int64_t> pos;
      for (int64_t r = 0; r < rows; ++r) for (int64_t s = 0; s < a.seq; ++s) pos.push_back(s);
      inputs[name] = HostTensor::ints(rows == 1 && n.type.rank() == 1 ? std::vector<int64_t>{a.seq} : std::vector<int64_t>{rows, a.seq}, pos);
    } else if (name == "input_ids") {
      inputs[name] = HostTensor::ints({a.seq}, std::vector<int64_t>(static_cast<size_t>(a.seq), 0));  // read by nothing once cut
    } else {
      throw std::runtime_error("unexpected model input '" + name + "'");
    }
  }

  int threads = 1;
  const auto t_open = std::chrono::steady_clock::now();
  const Interpreter interp = make_interpreter(graph, a.threads, threads);
  const double open_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_open).count();
  const RunOptions options;
  std::vector<float> out;
  std::vector<double> ms;
  for (int i = 0; i < a.warmup + a.runs; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    auto result = interp.run(inputs, options);
    const double t = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (i >= a.warmup) ms.push_back(t);
    if (i + 1 == a.warmup + a.runs) out = std::move(result.at("hidden_states").f32);
  }
  if (!a.output.empty()) {
    std::ofstream f(a.output, std::ios::binary);
    f.write(reinterpret_cast<const char*>(out.data()), static_cast<std::streamsize>(out.size() * sizeof(float)));
    if (!f) throw std::runtime_error(a.output + ": cannot write");
  }
  std::vector<double> sorted = ms;
  std::sort(sorted.begin(), sorted.end());
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  std::printf("{\"ms\": %.3f, \"runs_ms\": [", sorted[(sorted.size() - 1) / 2]);
  for (size_t i = 0; i < ms.size(); ++i) std::printf("%s%.3f", i ? ", " : "", ms[i]);
  std::printf("], \"threads\": %d, \"open_ms\": %.1f, \"rss_mb\": %.1f}\n", threads, open_ms, static_cast<double>(usage.ru_maxrss) / 1024.0);
  return 0;
} catch (const std::exception& e) {
  std::cerr << "bench_peer_loopvla: " << e.what() << "\n";
  return 1;
}
