// The reference interpreter: executes any verified graph on the runtime kernels. It is the only
// code that maps IR ops to kernels; generated runtimes never link it.
#pragma once

#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "interpreter/bf16_weights.h"
#include "interpreter/float_buffers.h"
#include "runtime/host_tensor.h"
#include "runtime/kernels.h"
#include "runtime/thread_pool.h"

namespace loopvla {

struct RunOptions {
  kernels::Mode mode = kernels::Mode::kFast;
  bool mark_all = false;  // also return every value marked for bisection, under its mark label
  std::string recipe;     // overrides every halting loop's recipe when not empty
  std::set<ValueId> capture;  // values whose rows to collect every time they are computed (calibration)
  int threads = 0;            // interpreters made for this run (verify's stages): their thread count; 0: the online cores
};

class Interpreter {
 public:
  // Weights are converted to f32 once here (F32 weights that are aligned are used in place),
  // except BF16 ones that only linears and embeddings read, which are never expanded: linears'
  // are packed once, as bf16 bits in the bf16 GEMM's pair layout, which the bf16 GEMM reads when
  // the graph's `precision` attribute is "bf16" and the f32 GEMM widens as it loads them otherwise
  // (the same f32 math, bit for bit, at half the memory); embedding rows are widened when gathered.
  // Packing reads the file with pread, so the mapping's pages are not made resident by it. The
  // kernels run on a pool of `threads` threads made here (0: the online cores); outputs do not
  // depend on the count.
  explicit Interpreter(const Graph& graph, int threads = 0);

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
  bool bf16_compute_;  // the graph's `precision` attribute is "bf16"
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<std::mutex> pool_lock_;  // runs share the pool one at a time
  std::map<std::string, Weight> weights_;
  // Dequantized weights, computed when first read as floats (runs hold pool_lock_, one at a time).
  mutable std::map<ValueId, std::vector<float>> folded_;
  // vision_rope's cos and sin tables (fixed by its attributes: grids, merge, theta, head_dim),
  // computed when first needed and shared by every block's q and k (per call, computing them
  // cost more than the rotation).
  struct RopeTables {
    std::vector<float> cos, sin;
  };
  mutable std::map<std::string, RopeTables> vision_rope_tables_;
  const RopeTables& vision_rope_tables(ValueId id) const;
  std::map<ValueId, std::vector<float>> packed_;  // linear weights in kernels::pack_linear_weights layout
  // BF16 linear weights in pack_bf16_linear_weights' layout: the bf16 GEMM's operand when
  // bf16_compute_ (the graph's precision), else widened by the f32 GEMM.
  std::map<ValueId, PackedBuffer> packed_bf16_;
  // Quantized linear weights kept quantized (kernels::pack_quantized_linear), run on the int8 GEMM.
  struct QuantizedLinear {
    std::vector<uint8_t> codes;
    std::vector<float> scales;
    int bits = 0;
    int64_t group = 0;
  };
  std::map<ValueId, QuantizedLinear> quantized_;
  // What runs compute in, kept from one run to the next (runs hold pool_lock_, one at a time).
  mutable FloatBuffers buffers_;
  mutable std::vector<float> scratch_;  // the kernels' context scratch, grown to the largest call

  const float* constant_floats(ValueId id) const;  // null for computed values
  void pack_linear_weights();
  void pack_bf16_weights();
  void pack_quantized_linear(ValueId id);

  friend class Execution;
};

}  // namespace loopvla
