// LoopVLA's halting logic (paper §3.2 "Remaining Mass Allocation" and §3.4 "Inference Recipe"),
// independent of the IR so generated runtimes link it alone.
//
//   r(1) = 1,  p(n) = s(n) r(n),  r(n+1) = r(n) (1 - s(n));  sum_{k<=n} p(k) = 1 - r(n+1)
//   fixed:k      run k iterations, select k
//   optimal      run N, select argmax_n p(n)
//   adaptive:θ   stop after the first n with sum_{k<=n} p(k) >= θ or max_{k<=n} p(k) >= r(n+1)
//                (else run N); select argmax over the visited iterations
// Ties in argmax go to the earliest iteration.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace loopvla {

struct HaltingRecipe {
  enum class Kind : uint8_t { kFixed, kOptimal, kAdaptive };
  Kind kind = Kind::kOptimal;
  int64_t fixed_iteration = 0;  // fixed:k (1-based)
  double theta = 0.68;          // adaptive:θ, in (0, 1]

  // "fixed:K", "optimal", "adaptive" (θ = 0.68) or "adaptive:THETA". `bound` is the loop's N.
  // Throws InputError for malformed text, K outside 1..N, θ outside (0, 1].
  static HaltingRecipe parse(const std::string& text, int64_t bound);
  std::string to_string() const;
};

class HaltingState {
 public:
  // Reserves room for `bound` iterations: push never allocates (generated steps rely on it).
  HaltingState(HaltingRecipe recipe, int64_t bound);
  // Back to no iterations, under `recipe`, keeping the reserved room.
  void reset(HaltingRecipe recipe);

  // Records iteration n's score s(n) (n = iterations() + 1); s is clamped to [0, 1].
  void push(double s);
  // Whether the recipe stops after the iterations pushed so far.
  bool should_stop() const;
  // 1-based iteration whose action is selected (after should_stop()).
  int64_t selected() const;

  int64_t iterations() const { return static_cast<int64_t>(s_.size()); }
  const std::vector<double>& s() const { return s_; }
  const std::vector<double>& p() const { return p_; }
  const std::vector<double>& remaining() const { return r_; }  // r(1) .. r(n+1): one longer

 private:
  HaltingRecipe recipe_;
  int64_t bound_;
  std::vector<double> s_, p_, r_;
};

}  // namespace loopvla
