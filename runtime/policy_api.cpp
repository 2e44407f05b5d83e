// The C API of a generated runtime (runtime/policy_api.h), the same for every model: it is
// compiled against the model's policy.h (for the step-shape fields of policy_inputs and
// policy_outputs) and calls the model's half (runtime/policy_model.h) only with checked
// arguments. loopvla's tests compile it against a hand-written model (tests/policy_api/).
#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <exception>
#include <iterator>
#include <memory>
#include <string>

#include "policy.h"
#include "runtime/error.h"
#include "runtime/policy_model.h"
#ifdef POLICY_HAS_INSTRUCTION
#include "runtime/policy_instruction.h"
#endif

namespace loopvla::policy {

HaltingRecipe halting_recipe(const policy_recipe& r) {
  HaltingRecipe out;
  out.kind = r.kind == POLICY_RECIPE_FIXED       ? HaltingRecipe::Kind::kFixed
             : r.kind == POLICY_RECIPE_OPTIMAL   ? HaltingRecipe::Kind::kOptimal
             : r.kind == POLICY_RECIPE_REMAINING ? HaltingRecipe::Kind::kRemaining
                                                 : HaltingRecipe::Kind::kAdaptive;
  out.fixed_iteration = r.fixed_iteration;
  out.theta = r.theta;
  return out;
}

policy_recipe c_recipe(const HaltingRecipe& r) {
  const policy_recipe_kind kind = r.kind == HaltingRecipe::Kind::kFixed       ? POLICY_RECIPE_FIXED
                                  : r.kind == HaltingRecipe::Kind::kOptimal   ? POLICY_RECIPE_OPTIMAL
                                  : r.kind == HaltingRecipe::Kind::kRemaining ? POLICY_RECIPE_REMAINING
                                                                              : POLICY_RECIPE_ADAPTIVE;
  return {kind, r.fixed_iteration, r.theta};
}

namespace {

void copy_error(const char* text, char* error, size_t error_size) {
  if (error != nullptr && error_size > 0) std::snprintf(error, error_size, "%s", text);
}

// The loop needs room for at least one iteration even when the model has no loop.
int64_t halting_bound(const ModelInfo& m) { return m.iterations > 0 ? m.iterations : 1; }

// 0 when S is within the bound and every input is set, else h.fail(...) saying which is not.
int check_inputs(policy_handle& h, const policy_inputs& in) {
  if (in.seq_len < 1 || in.seq_len > kModel.max_seq_len) {
    return h.fail("sequence length %lld is outside 1..%lld (the bound the code was generated for)", static_cast<long long>(in.seq_len),
                  static_cast<long long>(kModel.max_seq_len));
  }
  for (size_t i = 0; i < kModel.inputs.size(); ++i) {
    if (input_data(in, static_cast<int>(i)) != nullptr) continue;
    const int other = i < kModel.alternatives.size() ? kModel.alternatives[i] : -1;
    if (other < 0) return h.fail("input '%s' is not set", kModel.inputs[i].name);
    if (input_data(in, other) == nullptr) return h.fail("neither input '%s' nor '%s' is set", kModel.inputs[i].name, kModel.inputs[static_cast<size_t>(other)].name);
  }
  return 0;
}

int check_recipe(policy_handle& h, const policy_recipe& r) {
  if (r.kind != POLICY_RECIPE_FIXED && r.kind != POLICY_RECIPE_OPTIMAL && r.kind != POLICY_RECIPE_ADAPTIVE && r.kind != POLICY_RECIPE_REMAINING) {
    return h.fail("recipe: unknown kind");
  }
  if (r.kind == POLICY_RECIPE_FIXED && (r.fixed_iteration < 1 || r.fixed_iteration > kModel.iterations)) {
    return h.fail("recipe fixed:%lld: k must be within 1..%lld", static_cast<long long>(r.fixed_iteration), static_cast<long long>(kModel.iterations));
  }
  if (r.kind == POLICY_RECIPE_ADAPTIVE && !(r.theta > 0.0 && r.theta <= 1.0)) return h.fail("recipe adaptive: theta must be in (0, 1]");
  if (r.kind == POLICY_RECIPE_REMAINING && !(r.theta >= 0.0 && r.theta <= 1.0)) return h.fail("recipe remaining: tau must be in [0, 1]");
  return 0;
}

int64_t resolved_dim(int64_t d, const policy_outputs& o) {
  if (d == kSeqLenDim) return o.shape_seq_len;
  if (d == kIterationsDim) return o.shape_iterations;
  if (d == kIterationsPlusOneDim) return o.shape_iterations + 1;
  return d;
}

policy_tensor no_tensor() { return {nullptr, POLICY_F32, 0, {}, nullptr}; }

policy_tensor tensor_of(const TensorSpec& spec) {
  policy_tensor t = no_tensor();
  t.name = spec.name;
  t.dtype = spec.dtype;
  t.rank = spec.rank;
  for (int d = 0; d < spec.rank; ++d) t.shape[d] = spec.shape[d];
  return t;
}

}  // namespace
}  // namespace loopvla::policy

namespace loopvla::policy {
namespace {

// `storage` resized to hold `bytes` from a kArenaAlignment-aligned address, which it returns.
std::byte* aligned_block(std::vector<std::byte>& storage, size_t bytes) {
  storage.resize(bytes + kArenaAlignment);
  const auto address = reinterpret_cast<uintptr_t>(storage.data());
  return storage.data() + (kArenaAlignment - address % kArenaAlignment) % kArenaAlignment;
}

int pool_threads(int threads) {
  if (threads < 0) throw InputError("policy_open: threads must be 0 (the CPUs this process may run on) or more, not " + std::to_string(threads));
  return threads == 0 ? ThreadPool::default_threads() : threads;
}

}  // namespace
}  // namespace loopvla::policy

policy_handle::policy_handle(const char* weights_path, int threads, const loopvla::policy::ModelInfo& model)
    : file(weights_path, model.layout_hash),
      pool(std::make_unique<loopvla::ThreadPool>(loopvla::policy::pool_threads(threads))),
      decoded(static_cast<size_t>(model.decoded_floats)),
      halting(loopvla::policy::halting_recipe(model.default_recipe), loopvla::policy::halting_bound(model), model.selection) {
  arena = loopvla::policy::aligned_block(arena_storage_, static_cast<size_t>(model.arena_bytes));
  // One scratch for both kinds of kernel call: they run one at a time.
  scratch_floats = model.scratch_floats;
  if (model.context_scratch_floats != nullptr) scratch_floats = std::max(scratch_floats, model.context_scratch_floats(pool->size()));
  scratch = reinterpret_cast<float*>(loopvla::policy::aligned_block(scratch_storage_, static_cast<size_t>(scratch_floats) * sizeof(float)));
  context = {pool.get(), scratch, scratch_floats};
}

int policy_handle::fail(const char* format, ...) {
  va_list args;
  va_start(args, format);
  std::vsnprintf(error, sizeof error, format, args);
  va_end(args);
  return 1;
}

using loopvla::policy::kModel;

extern "C" {

policy_handle* policy_open(const char* weights_path, int threads, char* error, size_t error_size) {
  if (weights_path == nullptr) {
    loopvla::policy::copy_error("policy_open: the weights path must not be null", error, error_size);
    return nullptr;
  }
  try {
    std::unique_ptr<policy_handle> h = loopvla::policy::open_model(weights_path, threads);
#ifdef POLICY_HAS_INSTRUCTION
    h->instruction = loopvla::policy::open_instruction(weights_path);  // tokenizer.json beside the weights
#endif
    return h.release();
  } catch (const std::exception& e) {
    loopvla::policy::copy_error(e.what(), error, error_size);
    return nullptr;
  }
}

int policy_verify_weights(const policy_handle* h, char* error, size_t error_size) {
  if (h == nullptr) {
    loopvla::policy::copy_error("policy_verify_weights: the handle must not be null", error, error_size);
    return 1;
  }
  try {
    h->file.verify_payload();
    return 0;
  } catch (const std::exception& e) {
    loopvla::policy::copy_error(e.what(), error, error_size);
    return 1;
  }
}

int policy_step(policy_handle* h, const policy_inputs* in, const policy_recipe* recipe, policy_outputs* out) {
  if (h == nullptr) return 1;
  if (in == nullptr || out == nullptr) return h->fail("policy_step: inputs and outputs must not be null");
  const policy_recipe r = recipe != nullptr ? *recipe : kModel.default_recipe;
  if (loopvla::policy::check_inputs(*h, *in) != 0 || loopvla::policy::check_recipe(*h, r) != 0) return 1;
  try {
    return loopvla::policy::forward(*h, *in, loopvla::policy::halting_recipe(r), *out);
  } catch (const std::exception& e) {
    return h->fail("%s", e.what());
  }
}

int policy_threads(const policy_handle* h) { return h != nullptr ? h->pool->size() : 0; }

const char* policy_last_error(const policy_handle* h) { return h != nullptr ? h->error : "no handle"; }

void policy_close(policy_handle* h) { delete h; }

int policy_parse_recipe(const char* text, policy_recipe* recipe, char* error, size_t error_size) {
  if (recipe == nullptr) {
    loopvla::policy::copy_error("policy_parse_recipe: recipe must not be null", error, error_size);
    return 1;
  }
  try {
    *recipe = loopvla::policy::c_recipe(loopvla::HaltingRecipe::parse(text != nullptr ? text : "", kModel.iterations));
    return 0;
  } catch (const std::exception& e) {
    loopvla::policy::copy_error(e.what(), error, error_size);
    return 1;
  }
}

policy_recipe policy_default_recipe(void) { return kModel.default_recipe; }

#ifndef POLICY_HAS_INSTRUCTION
// With a tokenizer, runtime/policy_instruction.cpp defines it.
int policy_set_instruction(policy_handle* h, policy_inputs*, const char*) {
  if (h == nullptr) return 1;
  return h->fail("policy_set_instruction: this runtime was generated without a tokenizer (the model file carried no tokenizer.json; give codegen --assets DIR)");
}
#endif

int policy_unnormalize_actions(const float* normalized, int64_t count, float* out) {
#ifdef POLICY_HAS_ACTION_STATISTICS
  static constexpr double low[] = POLICY_ACTION_MIN, high[] = POLICY_ACTION_MAX;
  static constexpr int mask[] = POLICY_ACTION_MASK;
  constexpr int64_t dims = POLICY_ACTION_DIM;
  static_assert(std::size(low) == dims && std::size(high) == dims && std::size(mask) == dims, "one statistic per action dimension");
  if (normalized == nullptr || out == nullptr || count < 0 || count % dims != 0) return 1;
  for (int64_t i = 0; i < count; ++i) {
    const int64_t d = i % dims;
    // In double, as the client's numpy does on the float32 model output with float64 statistics.
    double v = std::clamp(static_cast<double>(normalized[i]), -1.0, 1.0);
    if (d == dims - 1) v = v < 0.5 ? 0.0 : 1.0;
    if (mask[d] != 0) v = 0.5 * (v + 1.0) * (high[d] - low[d]) + low[d];
    out[i] = static_cast<float>(v);
  }
  return 0;
#else
  (void)normalized, (void)count, (void)out;
  return 1;
#endif
}

int policy_input_count(void) { return static_cast<int>(kModel.inputs.size()); }

policy_tensor policy_input_spec(int index) {
  if (index < 0 || index >= policy_input_count()) return loopvla::policy::no_tensor();
  return loopvla::policy::tensor_of(kModel.inputs[static_cast<size_t>(index)]);
}

int policy_set_input(policy_inputs* in, int index, const void* data) {
  if (in == nullptr || index < 0 || index >= policy_input_count()) return 1;
  loopvla::policy::set_input(*in, index, data);
  return 0;
}

int policy_input_alternative(int index) {
  if (index < 0 || static_cast<size_t>(index) >= kModel.alternatives.size()) return -1;
  return kModel.alternatives[static_cast<size_t>(index)];
}

int policy_output_count(void) { return static_cast<int>(kModel.outputs.size()); }

policy_tensor policy_output(const policy_outputs* o, int index) {
  if (o == nullptr || index < 0 || index >= policy_output_count()) return loopvla::policy::no_tensor();
  policy_tensor t = loopvla::policy::tensor_of(kModel.outputs[static_cast<size_t>(index)]);
  for (int d = 0; d < t.rank; ++d) t.shape[d] = loopvla::policy::resolved_dim(t.shape[d], *o);
  t.data = loopvla::policy::output_data(*o, index);
  return t;
}

}  // extern "C"
