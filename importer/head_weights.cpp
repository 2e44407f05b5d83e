#include "importer/head_weights.h"

#include <cmath>
#include <set>

#include "runtime/io/tensor_io.h"
#include "runtime/error.h"
#include "runtime/random.h"

namespace loopvla {
namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::vector<float> initial_values(const std::string& name, const std::vector<int64_t>& shape, uint64_t seed) {
  int64_t count = 1;
  for (int64_t d : shape) count *= d;
  std::vector<float> v(static_cast<size_t>(count), 0.0f);
  SplitMix64 rng(seed ^ stable_hash(name));
  if (name.rfind("tokens.", 0) == 0) {
    for (float& x : v) x = rng.uniform_pm1();
  } else if (shape.size() == 2) {
    const float scale = std::sqrt(3.0f / static_cast<float>(shape[1]));
    for (float& x : v) x = scale * rng.uniform_pm1();
  } else if (ends_with(name, ".weight")) {
    std::fill(v.begin(), v.end(), 1.0f);  // a norm's gain
  }
  return v;
}

}  // namespace

std::shared_ptr<HeadWeights> init_head_weights(const LoopSpec& spec, int64_t hidden, uint64_t seed) {
  auto w = std::make_shared<HeadWeights>();
  for (const auto& [name, shape] : head_tensor_shapes(spec, hidden)) w->tensors[name] = HostTensor::floats(shape, initial_values(name, shape, seed));
  w->origin = "seed=" + std::to_string(seed);
  return w;
}

std::shared_ptr<HeadWeights> load_head_weights(const LoopSpec& spec, int64_t hidden, const std::string& path) {
  auto given = read_tensor_file(path);
  auto w = std::make_shared<HeadWeights>();
  std::set<std::string> expected;
  for (const auto& [name, shape] : head_tensor_shapes(spec, hidden)) {
    expected.insert(name);
    const auto it = given.find(name);
    if (it == given.end()) throw InputError(path + ": missing head tensor '" + name + "' (expected shape " + shape_string(shape) + ")");
    if (it->second.dtype != DType::kF32) throw InputError(path + ": head tensor '" + name + "' must be floating point");
    if (it->second.shape != shape) {
      throw InputError(path + ": head tensor '" + name + "' has shape " + shape_string(it->second.shape) + " but the conversion needs " + shape_string(shape));
    }
    for (float v : it->second.f32) {
      if (!std::isfinite(v)) throw InputError(path + ": head tensor '" + name + "' holds a NaN or infinity");
    }
    w->tensors[name] = std::move(it->second);
  }
  for (const auto& [name, t] : given) {
    if (!expected.count(name)) throw InputError(path + ": unexpected tensor '" + name + "' (not a head of this conversion)");
  }
  w->trained = true;
  w->origin = path;
  return w;
}

void register_head_weights(Graph& graph, std::shared_ptr<const HeadWeights> weights) {
  for (const auto& [name, t] : weights->tensors) {
    graph.add_weight(name, WeightRef{DType::kF32, t.shape, std::as_bytes(std::span(t.f32))});
  }
  graph.keep_alive(std::move(weights));
}

}  // namespace loopvla
