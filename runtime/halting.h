// LoopVLA's halting logic (paper §3.2 "Remaining Mass Allocation" and §3.4 "Inference Recipe"),
// independent of the IR so generated runtimes link it alone.
//
//   r(1) = 1,  p(n) = s(n) r(n),  r(n+1) = r(n) (1 - s(n));  sum_{k<=n} p(k) = 1 - r(n+1)
//   fixed:k      run k iterations, select k
//   optimal      run N, select argmax_n p(n)
//   adaptive:θ   stop after the first n with sum_{k<=n} p(k) >= θ or max_{k<=n} p(k) >= r(n+1)
//                (else run N); select argmax over the visited iterations
//   remaining:τ  stop after the first n with r(n+1) < τ, strictly (else run N) — StarVLA LoopOFT's
//                `remaining_mass < stop_threshold`, which has no max-p clause; select argmax
// Ties in argmax go to the earliest iteration.
//
// The selection rule is the model's, not the run's (its profile, passes/loop_spec.h): the paper's
// argmax over the visited p, or StarVLA's variants, which first let the last visited p absorb the
// remaining mass (p(n) += r(n+1), so the p sum to 1) and select by argmax over those p or simply the
// last iteration run. `remaining` stays r(1) .. r(n+1), before absorption.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace loopvla {

struct HaltingRecipe {
  enum class Kind : uint8_t { kFixed, kOptimal, kAdaptive, kRemaining };
  Kind kind = Kind::kOptimal;
  int64_t fixed_iteration = 0;  // fixed:k (1-based)
  double theta = 0.68;          // adaptive:θ in (0, 1]; remaining:τ in [0, 1] (τ = 0 never stops early)

  // "fixed:K", "optimal", "adaptive" (θ = 0.68), "adaptive:THETA" or "remaining:TAU". `bound` is the
  // loop's N. Throws InputError for malformed text, K outside 1..N, θ outside (0, 1], τ outside [0, 1].
  static HaltingRecipe parse(const std::string& text, int64_t bound);
  std::string to_string() const;
};

// The model's selection rule (see above); the default is the paper's.
struct HaltingSelection {
  enum class Rule : uint8_t { kArgmax, kLast };
  Rule rule = Rule::kArgmax;
  bool absorb_remaining = false;  // p(n_run) += r(n_run + 1) once the loop ends

  // "argmax" | "last"; throws InputError otherwise.
  static Rule parse_rule(const std::string& text);
};

class HaltingState {
 public:
  // Reserves room for `bound` iterations: push never allocates (generated steps rely on it).
  HaltingState(HaltingRecipe recipe, int64_t bound, HaltingSelection selection = {});
  // Back to no iterations, under `recipe`, keeping the reserved room.
  void reset(HaltingRecipe recipe);

  // Records iteration n's score s(n) (n = iterations() + 1); s is clamped to [0, 1].
  void push(double s);
  // Whether the recipe stops after the iterations pushed so far.
  bool should_stop() const;
  // Called once after the loop's last iteration: applies the selection's absorption to p.
  void finish();
  // 1-based iteration whose action is selected (after finish()).
  int64_t selected() const;

  int64_t iterations() const { return static_cast<int64_t>(s_.size()); }
  const std::vector<double>& s() const { return s_; }
  const std::vector<double>& p() const { return p_; }
  const std::vector<double>& remaining() const { return r_; }  // r(1) .. r(n+1): one longer

 private:
  HaltingRecipe recipe_;
  int64_t bound_;
  HaltingSelection selection_;
  bool finished_ = false;
  std::vector<double> s_, p_, r_;
};

}  // namespace loopvla
