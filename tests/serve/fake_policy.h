// A stand-in model for the policy server's tests: deterministic numbers from the request's
// bytes, so a client can predict every value of a reply exactly (tests/serve/check_policy_server.py
// computes the same formula independently). Shapes are StarVLA's: actions [B, 8, 7].
//
//   s_v  = sum of image v's bytes, L = sum of the instruction's bytes (unsigned)
//   normalized_actions[b, t, j] = float(((s_0 + 3 s_1 + 7 L + 11 t + 13 j) mod 1000) / 1000.0 - 0.5)
//   unnormalized_actions = 2 * normalized_actions;  halting_p[b, k] = float(1 / (k + 2)), k < 3
//   iterations_run[b] = L mod 8 + 1;  overlap = [1] once two calls were ever inside at once, else [0]
// An instruction "raise" makes the handler throw (the server must answer with an error).
#pragma once

#include <atomic>
#include <chrono>

#include "runtime/serve/serve_handler.h"

namespace loopvla::serve::test {

constexpr int kChunk = 8;
constexpr int kActionDim = 7;
constexpr int kHaltingEntries = 3;

class FakePolicy {
 public:
  explicit FakePolicy(std::chrono::milliseconds delay = std::chrono::milliseconds(0)) : delay_(delay) {}
  void operator()(std::span<const ServeExample> examples, ServeResult& result);

 private:
  std::chrono::milliseconds delay_;  // sleeps inside the handler, so overlapping calls would show
  std::atomic<int> inside_{0};
  std::atomic<bool> overlap_seen_{false};
};

// The formula above for one value (examples' image sums and instruction sum given).
float fake_action(std::uint64_t image0_sum, std::uint64_t image1_sum, std::uint64_t lang_sum, int step, int dim);

}  // namespace loopvla::serve::test
