#include "pipeline/optimize.h"

#include <algorithm>
#include <ostream>
#include <sstream>

#include "importer/model_file.h"
#include "importer/model_loader.h"
#include "passes/calibration_inputs.h"
#include "passes/memory_plan.h"
#include "runtime/error.h"
#include "runtime/io/safetensors.h"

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
  MemoryPlan plan;  // reported, not recorded in the IR: codegen plans at its own bound (passes/memory_plan.h)
  pipeline.add({"plan_memory", [&](Graph& g) { plan = plan_memory(g, o.plan_seq_len); }});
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
