// How two tensors differ: the statistics verify reports and the tolerance checks it applies.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "runtime/host_tensor.h"

namespace loopvla {

struct Tolerance {
  double atol = 1e-5;
  double rtol = 1e-5;
  // elementwise: every |a-b| <= atol + rtol |b| (numpy.allclose). max | mean | quantile: the
  // statistic of |a-b| <= atol, or the statistic of |a-b|/|b| <= rtol (as Polygraphy's check-stat).
  std::string check_stat = "elementwise";
  double quantile = 0.5;

  static Tolerance parse_stat(Tolerance base, const std::string& check_stat);  // throws InputError
};

struct Comparison {
  std::string name;
  std::vector<int64_t> shape_a, shape_b;
  bool shapes_match = true;
  int64_t elements = 0;
  double max_abs = 0;
  int64_t max_abs_index = -1;  // flat index into the tensor
  double max_rel = 0;
  double mean_abs = 0;
  double rms = 0;
  double cosine = 1;
  double min_atol = 0;  // the smallest atol that passes elementwise with rtol 0 (= max_abs)
  double min_rtol = 0;  // the smallest rtol that passes elementwise with atol 0
  std::vector<int64_t> histogram;  // counts of |a-b| per decade: [0], (0,1e-9], (1e-9,1e-8], ..., (1e-1,1], >1
  bool passed = false;

  nlohmann::ordered_json to_json() const;
};

// Compares b (the second model) against a (the reference side). Integer tensors must match exactly.
Comparison compare_tensors(const std::string& name, const HostTensor& a, const HostTensor& b, const Tolerance& tol);

// The decade labels of Comparison::histogram.
std::vector<std::string> histogram_labels();
std::string render_histogram(const Comparison& c);

}  // namespace loopvla
