// The halting logic against a direct transcription of the paper's equations, on many random
// score sequences and every recipe.
#include <gtest/gtest.h>

#include <algorithm>

#include "runtime/error.h"
#include "runtime/halting.h"
#include "runtime/random.h"

namespace loopvla {
namespace {

struct Transcription {
  std::vector<double> p, r;
  int64_t stop = 0;      // iterations run
  int64_t selected = 0;  // n*
};

// Paper §3.2/§3.4, written out plainly: p(n) = s(n) r(n), r(n+1) = r(n)(1 - s(n)).
Transcription transcribe(const std::vector<double>& s, const HaltingRecipe& recipe, int64_t bound) {
  Transcription t;
  t.r = {1.0};
  for (int64_t n = 1; n <= bound; ++n) {
    const double sn = s[static_cast<size_t>(n - 1)];
    t.p.push_back(sn * t.r.back());
    t.r.push_back(t.r.back() * (1 - sn));
    t.stop = n;
    if (recipe.kind == HaltingRecipe::Kind::kFixed && n == recipe.fixed_iteration) break;
    if (recipe.kind == HaltingRecipe::Kind::kAdaptive) {
      double sum = 0;
      for (double v : t.p) sum += v;
      if (sum >= recipe.theta || *std::max_element(t.p.begin(), t.p.end()) >= t.r.back()) break;
    }
  }
  t.selected = recipe.kind == HaltingRecipe::Kind::kFixed ? recipe.fixed_iteration
                                                          : std::max_element(t.p.begin(), t.p.end()) - t.p.begin() + 1;
  return t;
}

TEST(Halting, MatchesThePaperOnRandomScoreSequences) {
  SplitMix64 rng(42);
  int stopped_early = 0;
  for (int trial = 0; trial < 5000; ++trial) {
    const int64_t bound = 1 + static_cast<int64_t>(rng.next() % 12);
    std::vector<double> s(static_cast<size_t>(bound));
    // Mix of regimes: tiny, moderate and near-certain scores.
    const double scale = std::vector<double>{0.05, 0.5, 1.0}[rng.next() % 3];
    for (double& v : s) v = scale * (0.5 + 0.5 * rng.uniform_pm1());
    const std::vector<std::string> recipes = {"optimal", "adaptive:0.68", "adaptive:0.95", "adaptive:1", "adaptive:0.2",
                                              "fixed:" + std::to_string(1 + rng.next() % bound)};
    for (const auto& text : recipes) {
      const HaltingRecipe recipe = HaltingRecipe::parse(text, bound);
      HaltingState state(recipe, bound);
      do state.push(s[static_cast<size_t>(state.iterations())]);
      while (!state.should_stop());
      const Transcription want = transcribe(s, recipe, bound);
      ASSERT_EQ(state.iterations(), want.stop) << text << " trial " << trial;
      ASSERT_EQ(state.selected(), want.selected) << text << " trial " << trial;
      double sum = 0;
      for (int64_t n = 0; n < state.iterations(); ++n) {
        sum += state.p()[static_cast<size_t>(n)];
        ASSERT_DOUBLE_EQ(state.p()[static_cast<size_t>(n)], want.p[static_cast<size_t>(n)]);
        // Sum_{k<=n} p(k) = 1 - r(n+1)
        ASSERT_NEAR(sum, 1.0 - state.remaining()[static_cast<size_t>(n + 1)], 1e-12);
      }
      ASSERT_LE(sum, 1.0 + 1e-12);
      ASSERT_EQ(state.remaining().size(), static_cast<size_t>(state.iterations() + 1));
      // n* is the argmax over visited iterations (fixed: k).
      if (recipe.kind != HaltingRecipe::Kind::kFixed) {
        for (double p : state.p()) ASSERT_LE(p, state.p()[static_cast<size_t>(state.selected() - 1)]);
      }
      // θ = 1 never stops before N unless the max rule fires.
      if (text == "adaptive:1" && state.iterations() < bound) {
        const double best = *std::max_element(state.p().begin(), state.p().end());
        ASSERT_GE(best, state.remaining().back());
        ++stopped_early;
      }
    }
  }
  EXPECT_GT(stopped_early, 0) << "the max rule should fire in some trials";
}

TEST(Halting, RecipeParsing) {
  EXPECT_EQ(HaltingRecipe::parse("adaptive", 8).theta, 0.68);
  EXPECT_EQ(HaltingRecipe::parse("fixed:8", 8).fixed_iteration, 8);
  EXPECT_EQ(HaltingRecipe::parse("adaptive:0.95", 8).to_string(), "adaptive:0.95");
  EXPECT_EQ(HaltingRecipe::parse("remaining:0.32", 8).to_string(), "remaining:0.32");
  for (const char* bad : {"fixed:0", "fixed:9", "fixed:x", "adaptive:0", "adaptive:1.5", "adaptive:-1", "adaptive:0.5x", "greedy", ""}) {
    EXPECT_THROW(HaltingRecipe::parse(bad, 8), InputError) << bad;
  }
}

TEST(Halting, CertainFirstScoreStopsAdaptiveAtOnce) {
  HaltingState state(HaltingRecipe::parse("adaptive:0.68", 8), 8);
  state.push(0.9);
  EXPECT_TRUE(state.should_stop());
  EXPECT_EQ(state.selected(), 1);
  EXPECT_DOUBLE_EQ(state.remaining()[1], 0.1);
}

// StarVLA LoopOFT (VLM4A/LoopOFT.py, modeling_qwen3_vl.py @19a17c43), written out as its code does it:
//   p_t = s * r; r = r * (1 - s); break when r < stop_threshold; then p_list[-1] += r;
//   selected = argmax(p_list) (first on ties) or the last iteration run.
struct StarvlaTranscription {
  std::vector<double> p;
  int64_t run = 0, argmax = 0;
};

StarvlaTranscription transcribe_starvla(const std::vector<double>& s, double stop_threshold, int64_t bound) {
  StarvlaTranscription t;
  double r = 1.0;
  for (int64_t n = 1; n <= bound; ++n) {
    const double sn = s[static_cast<size_t>(n - 1)];
    t.p.push_back(sn * r);
    r = r * (1.0 - sn);
    t.run = n;
    if (r < stop_threshold) break;
  }
  t.p.back() += r;
  t.argmax = std::max_element(t.p.begin(), t.p.end()) - t.p.begin() + 1;
  return t;
}

TEST(Halting, RemainingRecipeWithAbsorptionMatchesStarvla) {
  SplitMix64 rng(7);
  int early = 0;
  for (int trial = 0; trial < 3000; ++trial) {
    const int64_t bound = 1 + static_cast<int64_t>(rng.next() % 24);
    std::vector<double> s(static_cast<size_t>(bound));
    for (double& v : s) v = 0.5 + 0.231 * (0.5 + 0.5 * rng.uniform_pm1());  // σ(σ(z)) lies in (0.5, 0.731)
    const double tau = std::vector<double>{0.0, 0.32, 0.5, 1e-3}[rng.next() % 4];
    const StarvlaTranscription want = transcribe_starvla(s, tau, bound);
    for (auto rule : {HaltingSelection::Rule::kArgmax, HaltingSelection::Rule::kLast}) {
      HaltingState state(HaltingRecipe::parse("remaining:" + std::to_string(tau), bound), bound, {rule, true});
      do state.push(s[static_cast<size_t>(state.iterations())]);
      while (!state.should_stop());
      state.finish();
      ASSERT_EQ(state.iterations(), want.run) << "tau " << tau << " trial " << trial;
      ASSERT_EQ(state.selected(), rule == HaltingSelection::Rule::kLast ? want.run : want.argmax);
      for (size_t n = 0; n < want.p.size(); ++n) ASSERT_DOUBLE_EQ(state.p()[n], want.p[n]);
      double sum = 0;
      for (double p : state.p()) sum += p;
      ASSERT_NEAR(sum, 1.0, 1e-12) << "absorbed p sum to 1";
      ASSERT_EQ(state.remaining().size(), static_cast<size_t>(state.iterations() + 1)) << "remaining is before absorption";
    }
    if (want.run < bound) ++early;
  }
  EXPECT_GT(early, 0);
}

TEST(Halting, RemainingRecipeIsStrict) {
  // r(2) = 1 - 0.5 = 0.5: remaining:0.5 does not stop (0.5 < 0.5 is false), remaining:0.50001 does.
  HaltingState state(HaltingRecipe::parse("remaining:0.5", 4), 4);
  state.push(0.5);
  EXPECT_FALSE(state.should_stop());
  HaltingState looser(HaltingRecipe::parse("remaining:0.50001", 4), 4);
  looser.push(0.5);
  EXPECT_TRUE(looser.should_stop());
  EXPECT_EQ(HaltingRecipe::parse("remaining:0", 4).theta, 0.0);
  for (const char* bad : {"remaining:", "remaining:-0.1", "remaining:1.5", "remaining:x"}) EXPECT_THROW(HaltingRecipe::parse(bad, 4), InputError) << bad;
  EXPECT_THROW(HaltingSelection::parse_rule("first"), InputError);
}

TEST(Halting, FinishWithoutAbsorptionChangesNothing) {
  HaltingState state(HaltingRecipe::parse("optimal", 3), 3);
  for (double s : {0.2, 0.7, 0.4}) state.push(s);
  const std::vector<double> before = state.p();
  state.finish();
  state.finish();
  EXPECT_EQ(state.p(), before);
  EXPECT_EQ(state.selected(), 2);
}

}  // namespace
}  // namespace loopvla
