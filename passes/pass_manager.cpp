#include "passes/pass_manager.h"

#include <algorithm>
#include <chrono>
#include <map>
#include <ostream>
#include <sstream>

#include "graph/text_format.h"
#include "graph/verifier.h"
#include "passes/calibration_inputs.h"
#include "passes/loopvla_passes.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

const LoopSpec& require_spec(const PassContext& context, const char* pass) {
  if (!context.spec) {
    throw InputError(std::string("pass '") + pass +
                     "' needs a loop spec (anchor layers, loop layers, iterations): run it on an HF checkpoint directory with the convert flags");
  }
  return *context.spec;
}

void run_truncate(Graph& g, PassContext& c) {
  const LoopSpec& spec = require_spec(c, "truncate");
  truncate_layers(g, spec.anchor_layers + spec.loop_layers);
}

void run_loopify(Graph& g, PassContext& c) {
  const LoopSpec& spec = require_spec(c, "loopify");
  loopify(g, spec.anchor_layers, spec.loop_layers, spec.iterations);
}

// With spec.heads false (the loop alone, for equivalence checks) there is nothing to attach.
void run_attach_heads(Graph& g, PassContext& c) {
  const LoopSpec& spec = require_spec(c, "attach_heads");
  if (!spec.heads) return;
  if (!c.register_head_weights) throw InputError("pass 'attach_heads' needs head weights (seeded or trained), which convert provides");
  c.register_head_weights(g);
  attach_heads(g, spec);
}

void run_quantize(Graph& g, PassContext& c) {
  if (c.quantize.format == "none") {
    if (!c.calibration.empty()) throw InputError("--calibration applies to --quantize int8 or int4:gG");
    return;
  }
  QuantizeOptions q = c.quantize;
  std::map<std::string, Activations> activations;
  if (!c.calibration.empty()) {
    activations = gather_activations(g, c.calibration, q);
    q.calibration = &activations;
  }
  quantize_weights(g, q);
  eliminate_dead_code(g);  // the float weights the quantized ones replace
}

void run_plan_memory(Graph& g, PassContext& c) {
  const int64_t seq_len = c.plan_seq_len > 0 ? c.plan_seq_len : default_plan_seq_len(g);
  if (seq_len > g.seq_bound()) throw InputError("--plan-seq-len must be within 1.." + std::to_string(g.seq_bound()));
  c.plan = plan_memory(g, seq_len);  // reported, not recorded in the IR: codegen plans at its own bound
}

// Passes that read no parameters.
Pass plain(std::string name, void (*fn)(Graph&)) {
  return {std::move(name), [fn](Graph& g, PassContext&) { fn(g); }};
}

}  // namespace

void cast_bf16(Graph& g);  // passes/cast_bf16.cpp

PassManager::PassManager(const std::vector<std::string>& names) {
  for (const auto& name : names) add(find_pass(name));
}

PassManager& PassManager::add(Pass pass) {
  passes_.push_back(std::move(pass));
  return *this;
}

void PassManager::run(Graph& graph, const PassOptions& options) const {
  PassContext context;
  run(graph, options, context);
}

void PassManager::run(Graph& graph, const PassOptions& options, PassContext& context) const {
  for (const Pass& pass : passes_) {
    const auto start = std::chrono::steady_clock::now();
    pass.run(graph, context);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (options.verify_each) {
      try {
        verify_graph(graph);
      } catch (const InputError& e) {
        throw std::logic_error("pass '" + pass.name + "' broke the graph: " + e.what());
      }
    }
    if (options.log && (options.print_after.count(pass.name) || options.print_after.count("all"))) {
      *options.log << "// ----- after " << pass.name << " -----\n" << print_graph(graph);
    }
    if (options.log && options.time_passes) *options.log << "// pass " << pass.name << ": " << ms << " ms\n";
  }
}

const std::vector<Pass>& registered_passes() {
  static const std::vector<Pass> passes = {
      {"truncate", run_truncate},
      {"loopify", run_loopify},
      {"attach_heads", run_attach_heads},
      plain("dce", eliminate_dead_code),
      plain("fuse_qkv", fuse_qkv),
      plain("fuse_gate_up", fuse_gate_up),
      plain("fuse_add_rms_norm", fuse_add_rms_norm),
      plain("fold_norm_gamma", fold_norm_gamma),
      plain("cse", eliminate_common_subexpressions),
      plain("fold_constants", fold_constants),
      plain("cast_bf16", cast_bf16),  // passes/cast_bf16.cpp: precision bf16 (optimize --precision bf16)
      {"quantize", run_quantize},
      {"plan_memory", run_plan_memory},
  };
  return passes;
}

const Pass& find_pass(const std::string& name) {
  for (const Pass& p : registered_passes()) {
    if (p.name == name) return p;
  }
  std::string known;
  for (const Pass& p : registered_passes()) known += (known.empty() ? "" : ", ") + p.name;
  throw InputError("unknown pass '" + name + "' (known: " + known + "; pipelines: convert, optimize)");
}

const std::vector<std::string>& default_optimization_passes() {
  static const std::vector<std::string> names = {"fuse_qkv", "fuse_gate_up", "fold_norm_gamma", "fuse_add_rms_norm", "fold_constants", "cse", "dce"};
  return names;
}

const std::vector<std::string>& pipeline_passes(const std::string& pipeline) {
  static const std::vector<std::string> convert = {"truncate", "loopify", "attach_heads", "dce"};
  static const std::vector<std::string> optimize = [] {
    std::vector<std::string> names = default_optimization_passes();
    names.insert(names.end(), {"quantize", "plan_memory"});
    return names;
  }();
  if (pipeline == "convert") return convert;
  if (pipeline == "optimize") return optimize;
  throw InputError("unknown pipeline '" + pipeline + "' (known: convert, optimize)");
}

std::vector<std::string> expand_pass_list(const std::string& text) {
  std::vector<std::string> names;
  std::stringstream in(text);
  for (std::string item; std::getline(in, item, ',');) {
    if (item.empty()) continue;
    if (item == "convert" || item == "optimize") {
      const auto& expanded = pipeline_passes(item);
      names.insert(names.end(), expanded.begin(), expanded.end());
    } else {
      find_pass(item);  // names an unknown pass before anything runs
      names.push_back(item);
    }
  }
  return names;
}

int64_t default_plan_seq_len(const Graph& graph) { return std::min<int64_t>(graph.seq_bound(), 256); }

}  // namespace loopvla
