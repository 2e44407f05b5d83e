// `policy --serve PORT`: the generated runtime behind StarVLA's websocket policy server
// (runtime/serve/policy_server.h). Compiled into the policy program only where Boost and msgpack-cxx
// were found (POLICY_WITH_SERVER). Each example's frames (primary, wrist: the compiled size) and
// `lang` go through policy_set_instruction and policy_step; the reply's data holds
// normalized_actions [B, chunk, dim] (the selected chunk) and, as extras, unnormalized_actions
// [B, chunk, dim] (StarVLA policies), halting_s / halting_p [B, N] (NaN past iterations_run),
// iterations_run [B] and selected_iteration [B].
#include "runtime/policy_serve.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <iostream>
#include <limits>

#include "policy.h"
#include "runtime/error.h"
#include "runtime/serve/policy_server.h"

#if defined(POLICY_VIEWS) && defined(POLICY_HAS_INSTRUCTION) && defined(POLICY_CHUNK)
#define POLICY_CAN_SERVE 1
#endif

namespace loopvla::policy_program {
#ifdef POLICY_CAN_SERVE
namespace {

constexpr int64_t kFrameBytes = int64_t{POLICY_FRAME_HEIGHT} * POLICY_FRAME_WIDTH * 3;
constexpr int64_t kChunkValues = int64_t{POLICY_CHUNK} * POLICY_ACTION_DIM;
constexpr int64_t kTrace = POLICY_MAX_ITERATIONS > 0 ? POLICY_MAX_ITERATIONS : 1;

// One model, its buffers made once: the server calls it for one batch at a time.
class ServedPolicy {
 public:
  ServedPolicy(policy_handle* handle, const policy_recipe& recipe) : handle_(handle), recipe_(recipe), frames_(POLICY_VIEWS * kFrameBytes) {}

  void operator()(std::span<const serve::ServeExample> examples, serve::ServeResult& result) {
    const auto batch = static_cast<int64_t>(examples.size());
    result.actions_shape = {batch, POLICY_CHUNK, POLICY_ACTION_DIM};
    result.normalized_actions.resize(static_cast<size_t>(batch * kChunkValues));
    const std::array<int64_t, 3> chunk_shape = {batch, POLICY_CHUNK, POLICY_ACTION_DIM};
    const std::array<int64_t, 2> trace_shape = {batch, kTrace};
    const std::array<int64_t, 1> batch_shape = {batch};
#ifdef POLICY_HAS_ACTION_STATISTICS
    std::span<float> unnormalized = result.extra("unnormalized_actions").resize_f32(chunk_shape);
#endif
    std::span<float> s = result.extra("halting_s").resize_f32(trace_shape), p = result.extra("halting_p").resize_f32(trace_shape);
    std::span<int32_t> run = result.extra("iterations_run").resize_i32(batch_shape), selected = result.extra("selected_iteration").resize_i32(batch_shape);
    std::fill(s.begin(), s.end(), std::numeric_limits<float>::quiet_NaN());
    std::fill(p.begin(), p.end(), std::numeric_limits<float>::quiet_NaN());
    for (int64_t b = 0; b < batch; ++b) {
      const policy_outputs& out = step(examples[static_cast<size_t>(b)], b);
      float* actions = result.normalized_actions.data() + b * kChunkValues;
      std::memcpy(actions, out.action, sizeof(float) * kChunkValues);
#ifdef POLICY_HAS_ACTION_STATISTICS
      policy_unnormalize_actions(actions, kChunkValues, unnormalized.data() + b * kChunkValues);
#endif
      std::copy_n(out.halting_s, out.iterations_run, s.begin() + b * kTrace);
      std::copy_n(out.halting_p, out.iterations_run, p.begin() + b * kTrace);
      run[static_cast<size_t>(b)] = static_cast<int32_t>(out.iterations_run);
      selected[static_cast<size_t>(b)] = static_cast<int32_t>(out.selected_iteration);
    }
  }

 private:
  // The server has checked the views' count, dtype and size (ServeSpec).
  const policy_outputs& step(const serve::ServeExample& example, int64_t index) {
    for (size_t v = 0; v < example.images.size(); ++v) std::memcpy(frames_.data() + v * kFrameBytes, example.images[v].pixels, kFrameBytes);
    in_ = policy_inputs{};
    in_.frames = frames_.data();
    in_.frame_height = POLICY_FRAME_HEIGHT;
    in_.frame_width = POLICY_FRAME_WIDTH;
    if (policy_set_instruction(handle_, &in_, example.lang.c_str()) != 0 || policy_step(handle_, &in_, &recipe_, &out_) != 0) {
      throw InputError("examples[" + std::to_string(index) + "]: " + policy_last_error(handle_));
    }
    return out_;
  }

  policy_handle* handle_;
  policy_recipe recipe_;
  std::vector<uint8_t> frames_;  // [views, height, width, 3], one example at a time
  policy_inputs in_{};
  policy_outputs out_{};
};

}  // namespace

int serve_policy(policy_handle* handle, const policy_recipe& recipe, const ServeArgs& args) {
  serve::ServeOptions options;
  options.host = args.host;
  options.port = args.port;
  options.metadata = {{"env", "libero"},          {"server", "loopvla policy"},      {"model", args.model},
                      {"views", POLICY_VIEWS},     {"frame", {{"height", POLICY_FRAME_HEIGHT}, {"width", POLICY_FRAME_WIDTH}}},
                      {"action_chunk", POLICY_CHUNK}, {"action_dim", POLICY_ACTION_DIM}, {"max_iterations", POLICY_MAX_ITERATIONS}};
  ServedPolicy policy(handle, recipe);
  serve::PolicyServer server(options, serve::ServeSpec{POLICY_VIEWS, POLICY_FRAME_HEIGHT, POLICY_FRAME_WIDTH}, std::ref(policy));
  std::cout << "serving " << args.model << " on " << args.host << ":" << server.port() << std::endl;  // tests read the port here
  server.run();
  return 0;
}
#else
int serve_policy(policy_handle*, const policy_recipe&, const ServeArgs&) {
  throw InputError("--serve needs a model that takes camera frames and an instruction (a vision tower, a tokenizer and an action head)");
}
#endif

}  // namespace loopvla::policy_program
