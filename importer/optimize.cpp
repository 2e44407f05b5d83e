#include "importer/optimize.h"

#include <algorithm>
#include <ostream>
#include <sstream>

#include "importer/model_file.h"
#include "importer/model_loader.h"
#include "runtime/io/safetensors.h"
#include "passes/memory_plan.h"
#include "runtime/error.h"
#include "runtime/interpreter/interpreter.h"
#include "runtime/io/tensor_io.h"

namespace loopvla {

void parse_quantize_flag(const std::string& flag, QuantizeOptions& o) {
  if (flag == "none" || flag == "int8") {
    o.format = flag;
    return;
  }
  if (flag.rfind("int4:g", 0) == 0) {
    try {
      size_t used = 0;
      o.group = std::stoll(flag.substr(6), &used);
      if (used == flag.size() - 6) {
        o.format = "int4";
        return;
      }
    } catch (const std::exception&) {
    }
  }
  throw InputError("--quantize '" + flag + "' is not none, int8 or int4:gG (G = 32, 64, 128)");
}

std::map<std::string, Activations> gather_activations(Graph& graph, const std::string& calibration_path, const QuantizeOptions& options,
                                                      int64_t max_rows) {
  const auto file = read_tensor_file(calibration_path);
  const auto ids = file.find("input_ids");
  if (ids == file.end() || ids->second.dtype != DType::kI64 || ids->second.shape.empty() || ids->second.shape.size() > 2) {
    throw InputError(calibration_path + ": needs 'input_ids' as an integer tensor [samples, S] or [S]");
  }
  const int64_t samples = ids->second.shape.size() == 2 ? ids->second.shape[0] : 1;
  RunOptions run;
  std::map<ValueId, std::vector<std::string>> weights_of_input;  // one input may feed several linears
  for (ValueId linear : quantizable_linears(graph, options)) {
    run.capture.insert(graph.node(linear).operands[0]);
    weights_of_input[graph.node(linear).operands[0]].push_back(attr_string(graph.node(graph.node(linear).operands[1]), "name"));
  }
  std::map<std::string, std::vector<float>> rows;
  const Interpreter interpreter(graph);
  for (int64_t s = 0; s < samples; ++s) {
    std::map<std::string, HostTensor> inputs;
    for (const auto& [name, t] : file) {  // sample s of every per-sample tensor
      HostTensor one = t;
      if (samples > 1 || ids->second.shape.size() == 2) {
        one.shape.erase(one.shape.begin());
        const size_t width = static_cast<size_t>(one.element_count());
        if (!t.f32.empty()) one.f32.assign(t.f32.begin() + static_cast<long>(s * width), t.f32.begin() + static_cast<long>((s + 1) * width));
        if (!t.i64.empty()) one.i64.assign(t.i64.begin() + static_cast<long>(s * width), t.i64.begin() + static_cast<long>((s + 1) * width));
      }
      inputs[name] = std::move(one);
    }
    complete_inputs(graph, inputs);
    const auto traced = interpreter.run_traced(inputs, run);
    for (const auto& [value, data] : traced.captured) {
      for (const std::string& weight : weights_of_input.at(value)) rows[weight].insert(rows[weight].end(), data.begin(), data.end());
    }
  }
  std::map<std::string, Activations> out;
  for (auto& [weight, data] : rows) {
    const int64_t width = graph.find_weight(weight)->shape[1];
    const int64_t total = static_cast<int64_t>(data.size()) / width;
    const int64_t stride = std::max<int64_t>(1, (total + max_rows - 1) / max_rows);
    Activations& a = out[weight];
    for (int64_t r = 0; r < total; r += stride, ++a.samples) a.rows.insert(a.rows.end(), data.begin() + r * width, data.begin() + (r + 1) * width);
  }
  return out;
}

nlohmann::json optimize_model(const std::string& in_path, const std::string& out_path, const OptimizeOptions& o) {
  Graph graph = load_graph(in_path);
  const SafetensorsFile header(in_path);  // for the source config
  nlohmann::json config = nlohmann::json::parse(header.metadata().at("loopvla.config"));
  std::vector<std::string> names;
  if (o.passes == "default") {
    names = {"fuse_qkv", "fuse_gate_up", "fold_norm_gamma", "fuse_add_rms_norm", "fold_constants", "cse", "dce"};
  } else if (o.passes != "none") {
    std::stringstream in(o.passes);
    std::string item;
    while (std::getline(in, item, ',')) if (!item.empty()) names.push_back(item);
  }
  PassManager pipeline;
  for (const auto& name : names) pipeline.add(find_pass(name));
  if (!o.calibration.empty() && o.quantize.format == "none") throw InputError("--calibration applies to --quantize int8 or int4:gG");
  std::map<std::string, Activations> activations;
  if (o.quantize.format != "none") {
    pipeline.add({"quantize", [&](Graph& g) {
                    QuantizeOptions q = o.quantize;
                    if (!o.calibration.empty()) {
                      activations = gather_activations(g, o.calibration, q);
                      q.calibration = &activations;
                    }
                    quantize_weights(g, q);
                  }});
    pipeline.add(find_pass("dce"));
  }
  if (o.plan_seq_len < 1 || o.plan_seq_len > graph.seq_bound()) {
    throw InputError("--plan-seq-len must be within 1.." + std::to_string(graph.seq_bound()));
  }
  MemoryPlan plan;
  pipeline.add({"plan_memory", [&](Graph& g) {
                  plan = plan_memory(g, o.plan_seq_len);
                  annotate_memory_plan(g, plan);
                }});
  pipeline.run(graph, o.pass_options);
  if (o.pass_options.log) *o.pass_options.log << describe_memory_plan(plan) << "\n";
  names.push_back((o.quantize.format == "int4" ? "quantize:int4:g" + std::to_string(o.quantize.group) : "quantize:" + o.quantize.format) +
                  (o.calibration.empty() ? "" : ":calibrated"));
  config["optimize"] = {{"passes", names}, {"source", in_path},
                        {"memory_plan", {{"seq_len", plan.seq_len}, {"arena_bytes", plan.arena_bytes}, {"naive_bytes", plan.naive_bytes}, {"buffers", plan.buffers.size()}}}};
  write_model_file(out_path, graph, config);
  return config;
}

}  // namespace loopvla
