#include "verify/compare.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "runtime/error.h"

namespace loopvla {
namespace {

constexpr int kDecades = 9;  // 1e-9 .. 1

size_t histogram_bin(double d) {
  if (d == 0) return 0;
  if (!std::isfinite(d) || d > 1) return kDecades + 2;
  const int decade = static_cast<int>(std::ceil(std::log10(d)));  // (10^(k-1), 10^k]
  return static_cast<size_t>(std::clamp(decade + kDecades, 0, kDecades) + 1);
}

double statistic(std::vector<double> values, const Tolerance& tol) {
  if (values.empty()) return 0;
  if (tol.check_stat == "max") return *std::max_element(values.begin(), values.end());
  if (tol.check_stat == "mean") {
    double sum = 0;
    for (double v : values) sum += v;
    return sum / static_cast<double>(values.size());
  }
  const size_t k = static_cast<size_t>(std::clamp(tol.quantile, 0.0, 1.0) * static_cast<double>(values.size() - 1));
  std::nth_element(values.begin(), values.begin() + static_cast<long>(k), values.end());
  return values[k];
}

}  // namespace

Tolerance Tolerance::parse_stat(Tolerance base, const std::string& check_stat) {
  if (check_stat == "elementwise" || check_stat == "max" || check_stat == "mean") {
    base.check_stat = check_stat;
    return base;
  }
  if (check_stat.rfind("quantile:", 0) == 0) {
    try {
      size_t used = 0;
      base.quantile = std::stod(check_stat.substr(9), &used);
      if (used == check_stat.size() - 9 && base.quantile >= 0 && base.quantile <= 1) {
        base.check_stat = "quantile";
        return base;
      }
    } catch (const std::exception&) {
    }
  }
  throw InputError("--check-stat '" + check_stat + "' is not elementwise, max, mean or quantile:Q with Q in [0, 1]");
}

Comparison compare_tensors(const std::string& name, const HostTensor& a, const HostTensor& b, const Tolerance& tol) {
  Comparison c;
  c.name = name;
  c.shape_a = a.shape;
  c.shape_b = b.shape;
  c.histogram.assign(kDecades + 3, 0);
  c.shapes_match = a.shape == b.shape && a.dtype == b.dtype;
  if (!c.shapes_match) return c;
  c.elements = a.element_count();
  if (a.dtype == DType::kI64) {
    for (size_t i = 0; i < a.i64.size(); ++i) {
      const double d = std::abs(static_cast<double>(a.i64[i] - b.i64[i]));
      if (d > c.max_abs) {
        c.max_abs = d;
        c.max_abs_index = static_cast<int64_t>(i);
      }
      ++c.histogram[histogram_bin(d)];
    }
    c.min_atol = c.max_abs;
    c.passed = c.max_abs == 0;
    return c;
  }
  std::vector<double> abs_diff(a.f32.size()), rel_diff(a.f32.size());
  double sum_abs = 0, sum_sq = 0, dot = 0, na = 0, nb = 0;
  bool elementwise_ok = true;
  for (size_t i = 0; i < a.f32.size(); ++i) {
    const double x = a.f32[i], y = b.f32[i];
    const double d = (std::isnan(x) && std::isnan(y)) ? 0.0 : std::abs(x - y);
    const double r = d == 0 ? 0.0 : d / std::abs(x);  // x = 0 with d > 0: infinite relative error
    abs_diff[i] = std::isnan(d) ? INFINITY : d;
    rel_diff[i] = std::isnan(r) ? INFINITY : r;
    if (abs_diff[i] > c.max_abs || c.max_abs_index < 0) {
      c.max_abs = abs_diff[i];
      c.max_abs_index = static_cast<int64_t>(i);
    }
    c.max_rel = std::max(c.max_rel, rel_diff[i]);
    sum_abs += abs_diff[i];
    sum_sq += abs_diff[i] * abs_diff[i];
    dot += x * y;
    na += x * x;
    nb += y * y;
    elementwise_ok &= abs_diff[i] <= tol.atol + tol.rtol * std::abs(x);
    ++c.histogram[histogram_bin(abs_diff[i])];
  }
  const double n = static_cast<double>(std::max<size_t>(1, a.f32.size()));
  c.mean_abs = sum_abs / n;
  c.rms = std::sqrt(sum_sq / n);
  c.cosine = (na == 0 && nb == 0) ? 1.0 : dot / std::sqrt(na * nb);
  c.min_atol = c.max_abs;
  c.min_rtol = c.max_rel;
  if (tol.check_stat == "elementwise") {
    c.passed = elementwise_ok;
  } else {
    c.passed = statistic(abs_diff, tol) <= tol.atol || statistic(rel_diff, tol) <= tol.rtol;
  }
  return c;
}

std::vector<std::string> histogram_labels() {
  std::vector<std::string> labels = {"0"};
  labels.push_back("<=1e-9");
  for (int k = -8; k <= 0; ++k) labels.push_back("<=1e" + std::to_string(k));
  labels.push_back(">1");
  return labels;
}

std::string render_histogram(const Comparison& c) {
  const auto labels = histogram_labels();
  const int64_t most = std::max<int64_t>(1, *std::max_element(c.histogram.begin(), c.histogram.end()));
  std::ostringstream out;
  for (size_t i = 0; i < c.histogram.size(); ++i) {
    if (c.histogram[i] == 0) continue;
    const int bar = static_cast<int>(40 * c.histogram[i] / most);
    out << "      " << labels[i] << std::string(8 - std::min<size_t>(8, labels[i].size()), ' ') << " " << std::string(static_cast<size_t>(std::max(1, bar)), '#')
        << " " << c.histogram[i] << "\n";
  }
  return out.str();
}

nlohmann::ordered_json Comparison::to_json() const {
  nlohmann::ordered_json j = {{"name", name}, {"passed", passed}, {"shape_a", shape_a}, {"shape_b", shape_b}, {"shapes_match", shapes_match}};
  if (!shapes_match) return j;
  auto finite = [](double v) -> nlohmann::ordered_json { return std::isfinite(v) ? nlohmann::ordered_json(v) : nlohmann::ordered_json("inf"); };
  j.update({{"elements", elements}, {"max_abs", finite(max_abs)}, {"max_abs_index", max_abs_index}, {"max_rel", finite(max_rel)},
            {"mean_abs", finite(mean_abs)}, {"rms", finite(rms)}, {"cosine", finite(cosine)}, {"min_atol", finite(min_atol)},
            {"min_rtol", finite(min_rtol)}, {"histogram", histogram}});
  return j;
}

}  // namespace loopvla
