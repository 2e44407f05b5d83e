// The reference interpreter: executes any verified graph on the runtime kernels. It is the only
// code that maps IR ops to kernels; generated runtimes never link it.
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "runtime/host_tensor.h"
#include "runtime/kernels.h"

namespace loopvla {

struct RunOptions {
  kernels::Mode mode = kernels::Mode::kFast;
  bool mark_all = false;  // also return every value marked for bisection, under its mark label
  std::string recipe;     // overrides every halting loop's recipe when not empty
  std::set<ValueId> capture;  // values whose rows to collect every time they are computed (calibration)
};

class Interpreter {
 public:
  // Weights are converted to f32 once here (F32 weights that are aligned are used in place).
  explicit Interpreter(const Graph& graph);

  // Inputs by name (every graph input must be given, with the declared dtype and a shape that
  // binds S consistently). Returns the graph's outputs, plus marked values with mark_all.
  std::map<std::string, HostTensor> run(const std::map<std::string, HostTensor>& inputs, const RunOptions& options) const;

  // As run, also returning the labels of the marked values in execution order (for bisection).
  struct Traced {
    std::map<std::string, HostTensor> outputs;
    std::vector<std::string> mark_order;
    std::map<ValueId, std::vector<float>> captured;  // RunOptions::capture: rows of every execution, in order
  };
  Traced run_traced(const std::map<std::string, HostTensor>& inputs, const RunOptions& options) const;

 private:
  struct Weight {
    std::vector<float> converted;  // empty when `data` points into the mapped file
    const float* data = nullptr;
  };
  const Graph& graph_;
  std::map<std::string, Weight> weights_;
  std::map<ValueId, std::vector<float>> folded_;  // constants computed at load (dequantized weights)
  std::map<ValueId, std::vector<float>> packed_;  // linear weights in kernels::pack_linear_weights layout

  const float* constant_floats(ValueId id) const;  // null for computed values
  void pack_linear_weights();

  friend class Execution;
};

}  // namespace loopvla
