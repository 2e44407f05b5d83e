#include "pipeline/optimize.h"

#include <algorithm>
#include <ostream>
#include <sstream>

#include "importer/json_file.h"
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
  const auto config_text = header.metadata().find("loopvla.config");
  if (config_text == header.metadata().end()) throw InputError(in_path + ": not a loop-form model (no loopvla.config in the metadata)");
  nlohmann::json config = parse_json_text(config_text->second, in_path + ": loopvla.config");
  // The optimizations asked for, then the rest of the optimize pipeline (quantize, plan_memory).
  std::vector<std::string> names = o.passes == "default" ? default_optimization_passes()
                                   : o.passes == "none"  ? std::vector<std::string>{}
                                                         : expand_pass_list(o.passes);
  if (o.precision != "f32" && o.precision != "bf16") throw InputError("--precision '" + o.precision + "' is not f32 or bf16");
  if (o.quantize.tower && o.quantize.format == "none") throw InputError("--quantize-tower needs --quantize int8 or int4:gG");
  if (o.precision == "bf16") names.push_back("cast_bf16");
  PassManager pipeline(names);
  const auto& all = pipeline_passes("optimize");
  for (auto it = std::find(all.begin(), all.end(), "quantize"); it != all.end(); ++it) pipeline.add(find_pass(*it));
  if (o.plan_seq_len < 0 || o.plan_seq_len > graph.seq_bound()) {
    throw InputError("--plan-seq-len must be within 1.." + std::to_string(graph.seq_bound()));
  }
  PassContext context;
  context.quantize = o.quantize;
  context.calibration = o.calibration;
  context.plan_seq_len = o.plan_seq_len;
  pipeline.run(graph, o.pass_options, context);
  const MemoryPlan& plan = context.plan;
  if (o.pass_options.log) *o.pass_options.log << describe_memory_plan(plan) << "\n";
  names.push_back((o.quantize.format == "int4" ? "quantize:int4:g" + std::to_string(o.quantize.group) : "quantize:" + o.quantize.format) +
                  (o.quantize.tower ? ":tower" : "") + (o.calibration.empty() ? "" : ":calibrated"));
  config["optimize"] = {
      {"passes", names},
      {"source", in_path},
      {"precision", o.precision},
      {"memory_plan",
       {{"seq_len", plan.seq_len}, {"arena_bytes", plan.arena_bytes}, {"naive_bytes", plan.naive_bytes}, {"buffers", plan.buffers.size()}}}};
  write_model_file(out_path, graph, config, model_file_assets(header));
  return config;
}

}  // namespace loopvla
