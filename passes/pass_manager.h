// The pass pipeline: an explicit, named, ordered list of passes. The verifier runs after every
// pass when asked (tests, debug); a pass's output can be printed; per-pass time is reported.
//
// Every pass is registered by name (registered_passes), the structural conversion passes and the
// quantizer and memory planner too; the parameters those need come in a PassContext. The two
// pipelines the toolchain runs are named lists here (pipeline_passes("convert" | "optimize")), so
// `loopvla print --passes convert` runs exactly what `loopvla convert` runs.
#pragma once

#include <functional>
#include <iosfwd>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "passes/loop_spec.h"
#include "passes/memory_plan.h"
#include "passes/passes.h"

namespace loopvla {

// What the parameterized passes read. A pass whose parameters are missing refuses with an error
// naming the pass and what it needs.
struct PassContext {
  std::optional<LoopSpec> spec;  // truncate, loopify, attach_heads: a validated, resolved spec
  // attach_heads: puts the token and head weights (seeded or trained) into the weight table.
  std::function<void(Graph&)> register_head_weights;
  QuantizeOptions quantize;  // quantize (format none: nothing to do)
  std::string calibration;   // quantize: calibration inputs (passes/calibration_inputs.h)
  int64_t plan_seq_len = 0;  // plan_memory: the sequence length planned for; 0: the graph's bound, at most 256
  MemoryPlan plan;           // plan_memory's result
};

struct Pass {
  std::string name;
  std::function<void(Graph&, PassContext&)> run;
};

struct PassOptions {
  bool verify_each = true;
  std::set<std::string> print_after;  // pass names, or "all"
  bool time_passes = false;
  std::ostream* log = nullptr;  // where dumps and timings go (required for either)
};

class PassManager {
 public:
  PassManager() = default;
  // The registered passes of `names`, in order (unknown names: InputError).
  explicit PassManager(const std::vector<std::string>& names);
  PassManager& add(Pass pass);
  void run(Graph& graph, const PassOptions& options, PassContext& context) const;
  void run(Graph& graph, const PassOptions& options) const;  // passes without parameters
  const std::vector<Pass>& passes() const { return passes_; }

 private:
  std::vector<Pass> passes_;
};

// Every pass the toolchain knows, by name (for --passes LIST).
const std::vector<Pass>& registered_passes();
const Pass& find_pass(const std::string& name);  // throws InputError naming the known ones

// The named pipelines: "convert" (truncate, loopify, attach_heads, dce) and "optimize" (the
// default optimizations, then quantize, which removes the float weights it replaced, and
// plan_memory).
const std::vector<std::string>& pipeline_passes(const std::string& pipeline);
// The default optimization passes alone (optimize's `--passes default`).
const std::vector<std::string>& default_optimization_passes();
// A --passes value: comma-separated pass names, where a pipeline's name stands for its passes.
std::vector<std::string> expand_pass_list(const std::string& text);

// The default plan_memory length for a graph: min(seq_bound, 256).
int64_t default_plan_seq_len(const Graph& graph);

}  // namespace loopvla
