#include "runtime/halting.h"

#include <algorithm>
#include <charconv>
#include <stdexcept>
#include <cstdio>

#include "runtime/error.h"

namespace loopvla {

HaltingRecipe HaltingRecipe::parse(const std::string& text, int64_t bound) {
  HaltingRecipe r;
  auto number_after = [&](size_t at) -> std::string { return text.substr(at); };
  try {
    if (text == "optimal") {
      r.kind = Kind::kOptimal;
    } else if (text.rfind("fixed:", 0) == 0) {
      r.kind = Kind::kFixed;
      size_t used = 0;
      const std::string k = number_after(6);
      r.fixed_iteration = std::stoll(k, &used);
      if (used != k.size()) throw std::invalid_argument(k);
      if (r.fixed_iteration < 1 || r.fixed_iteration > bound) {
        throw InputError("recipe '" + text + "': k must be within 1.." + std::to_string(bound) + " (the loop's iterations)");
      }
    } else if (text == "adaptive" || text.rfind("adaptive:", 0) == 0) {
      r.kind = Kind::kAdaptive;
      if (text != "adaptive") {
        size_t used = 0;
        const std::string t = number_after(9);
        r.theta = std::stod(t, &used);
        if (used != t.size()) throw std::invalid_argument(t);
      }
      if (!(r.theta > 0.0 && r.theta <= 1.0)) throw InputError("recipe '" + text + "': θ must be in (0, 1]");
    } else if (text.rfind("remaining:", 0) == 0) {
      r.kind = Kind::kRemaining;
      size_t used = 0;
      const std::string t = number_after(10);
      r.theta = std::stod(t, &used);
      if (used != t.size()) throw std::invalid_argument(t);
      if (!(r.theta >= 0.0 && r.theta <= 1.0)) throw InputError("recipe '" + text + "': τ must be in [0, 1]");
    } else {
      throw std::invalid_argument(text);
    }
  } catch (const std::invalid_argument&) {
    throw InputError("recipe '" + text + "' is not fixed:K, optimal, adaptive:THETA or remaining:TAU");
  } catch (const std::out_of_range&) {
    throw InputError("recipe '" + text + "': number out of range");
  }
  return r;
}

std::string HaltingRecipe::to_string() const {
  switch (kind) {
    case Kind::kFixed: return "fixed:" + std::to_string(fixed_iteration);
    case Kind::kOptimal: return "optimal";
    case Kind::kAdaptive:
    case Kind::kRemaining: {
      // The shortest text that parses back to the same double (0.2, not 0.20000000000000001).
      char buf[32];
      const auto end = std::to_chars(buf, buf + sizeof buf, theta).ptr;
      return std::string(kind == Kind::kAdaptive ? "adaptive:" : "remaining:") + std::string(buf, end);
    }
  }
  return "?";
}

HaltingSelection::Rule HaltingSelection::parse_rule(const std::string& text) {
  if (text == "argmax") return Rule::kArgmax;
  if (text == "last") return Rule::kLast;
  throw InputError("selection rule '" + text + "' is not argmax or last");
}


HaltingState::HaltingState(HaltingRecipe recipe, int64_t bound, HaltingSelection selection)
    : recipe_(recipe), bound_(bound), selection_(selection) {
  s_.reserve(static_cast<size_t>(bound));
  p_.reserve(static_cast<size_t>(bound));
  r_.reserve(static_cast<size_t>(bound) + 1);
  r_.push_back(1.0);
}

void HaltingState::reset(HaltingRecipe recipe) {
  recipe_ = recipe;
  finished_ = false;
  s_.clear();
  p_.clear();
  r_.assign(1, 1.0);
}

void HaltingState::push(double s) {
  if (iterations() >= bound_ || finished_) throw std::logic_error("halting: more iterations than the loop's bound, or after finish()");
  s = std::clamp(s, 0.0, 1.0);
  const double r = r_.back();
  s_.push_back(s);
  p_.push_back(s * r);
  r_.push_back(r * (1.0 - s));
}

bool HaltingState::should_stop() const {
  const int64_t n = iterations();
  if (n >= bound_) return true;
  switch (recipe_.kind) {
    case HaltingRecipe::Kind::kFixed: return n >= recipe_.fixed_iteration;
    case HaltingRecipe::Kind::kOptimal: return false;
    case HaltingRecipe::Kind::kAdaptive: {
      if (n == 0) return false;
      double cumulative = 0;  // the paper's sum of p(1..n); equals 1 - r(n+1) up to rounding
      for (double p : p_) cumulative += p;
      const double best = *std::max_element(p_.begin(), p_.end());
      return cumulative >= recipe_.theta || best >= r_.back();
    }
    case HaltingRecipe::Kind::kRemaining: return n > 0 && r_.back() < recipe_.theta;
  }
  return true;
}

void HaltingState::finish() {
  if (finished_) return;
  finished_ = true;
  if (selection_.absorb_remaining && !p_.empty()) p_.back() += r_.back();
}

int64_t HaltingState::selected() const {
  if (recipe_.kind == HaltingRecipe::Kind::kFixed) return std::min(recipe_.fixed_iteration, iterations());
  if (p_.empty()) return 0;
  if (selection_.rule == HaltingSelection::Rule::kLast) return iterations();
  return static_cast<int64_t>(std::max_element(p_.begin(), p_.end()) - p_.begin()) + 1;
}

}  // namespace loopvla
