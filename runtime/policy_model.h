// The meeting point of a generated model.cpp and the C API (runtime/policy_api.cpp). The C API
// does everything that is the same for every model: it checks arguments and recipes, keeps the
// error text, owns the handle's buffers and answers the tensor-spec queries from tables. The
// generated model.cpp supplies what only it knows, declared here: its constants and tables
// (kModel), its handle (the weights struct bound into the mapped file) and `forward`, plus the
// three switches that reach the fields of its policy_inputs and policy_outputs.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "runtime/exec_context.h"
#include "runtime/halting.h"
#include "runtime/packed_weights.h"
#include "runtime/policy_api.h"
#include "runtime/thread_pool.h"

namespace loopvla::policy {

struct InstructionState;  // runtime/policy_instruction.h

inline constexpr size_t kArenaAlignment = 64;  // the memory plan's (passes/memory_plan.h)

// Output dimensions known only after a step (TensorSpec::shape); inputs use kSeqLenDim alone.
inline constexpr int64_t kSeqLenDim = -1;             // the step's S
inline constexpr int64_t kIterationsDim = -2;         // iterations the loop ran
inline constexpr int64_t kIterationsPlusOneDim = -3;  // remaining mass: r(1) .. r(n+1)

struct TensorSpec {
  const char* name = nullptr;
  policy_dtype dtype = POLICY_F32;
  int rank = 0;
  int64_t shape[POLICY_MAX_RANK] = {};  // sizes, or kSeqLenDim / kIterationsDim / kIterationsPlusOneDim
};

// What the generated model.cpp tells the C API about its model.
struct ModelInfo {
  int64_t max_seq_len = 0;     // S bound the code was generated (and the arena planned) for
  int64_t iterations = 0;      // N: the loop's bound (0: no loop)
  policy_recipe default_recipe = {POLICY_RECIPE_OPTIMAL, 0, 0.68};
  HaltingSelection selection;  // the model's selection rule (its profile)
  uint64_t layout_hash = 0;    // of the packed weights' table the code binds
  int64_t arena_bytes = 0;     // the memory plan's peak at max_seq_len
  int64_t scratch_floats = 0;  // the largest scratch a single-threaded kernel call needs
  // The largest *_context_scratch_floats of the threaded kernel calls (linear, gate_up_swiglu,
  // attention) at max_seq_len, for a pool of `threads`: known only at open. Null: none.
  int64_t (*context_scratch_floats)(int threads) = nullptr;
  int64_t decoded_floats = 0;  // quantized weights read as floats, decoded at open
  std::span<const TensorSpec> inputs;
  // Per input, the index of one that may be set instead of it (a vision model's frames and
  // pixel_values), or -1; empty: every input is required.
  std::span<const int> alternatives;
  std::span<const TensorSpec> outputs;
};

HaltingRecipe halting_recipe(const policy_recipe& r);
policy_recipe c_recipe(const HaltingRecipe& r);

}  // namespace loopvla::policy

// An open model: the mapped weights, the thread pool and every buffer a step uses, made once here
// so that policy_step never allocates and never starts a thread. The generated model.cpp derives
// its handle from this one, adding its weights struct.
struct policy_handle {
  // threads: the pool's size, 0 for ThreadPool::default_threads() (the CPUs in the affinity
  // mask); negative or above ThreadPool::kMaxThreads is an InputError.
  policy_handle(const char* weights_path, int threads, const loopvla::policy::ModelInfo& model);
  virtual ~policy_handle() = default;
  policy_handle(const policy_handle&) = delete;
  policy_handle& operator=(const policy_handle&) = delete;

  // Formats the reason into `error` and returns 1, policy_step's failure code.
  [[gnu::format(printf, 2, 3)]] int fail(const char* format, ...);

  loopvla::PackedWeights file;
  std::unique_ptr<loopvla::ThreadPool> pool;
  std::byte* arena = nullptr;   // kArenaAlignment-aligned, arena_bytes long
  // The kernels' working memory, one call at a time: kArenaAlignment-aligned, scratch_floats
  // long (the larger of ModelInfo::scratch_floats and context_scratch_floats(pool->size())).
  float* scratch = nullptr;
  int64_t scratch_floats = 0;
  loopvla::kernels::ExecContext context;  // the pool and the scratch, for the threaded kernels
  std::vector<float> decoded;   // quantized weights decoded at open
  loopvla::HaltingState halting;
  // The tokenizer and the prompt's buffers (policy_set_instruction); null in runtimes without one.
  std::shared_ptr<loopvla::policy::InstructionState> instruction;
  char error[512] = "";

 private:
  std::vector<std::byte> arena_storage_, scratch_storage_;
};

// Defined by the generated model.cpp.
namespace loopvla::policy {

extern const ModelInfo kModel;
// Throws InputError (or any std::exception) when the weights file cannot be used.
std::unique_ptr<policy_handle> open_model(const char* weights_path, int threads);
// One step on checked arguments: 0, or h.fail(...) naming what is wrong with the inputs.
int forward(policy_handle& h, const policy_inputs& in, const HaltingRecipe& recipe, policy_outputs& out);
// The fields of the model's structs by index (kModel.inputs / kModel.outputs order).
const void* input_data(const policy_inputs& in, int index);
void set_input(policy_inputs& in, int index, const void* data);
const void* output_data(const policy_outputs& out, int index);

}  // namespace loopvla::policy
