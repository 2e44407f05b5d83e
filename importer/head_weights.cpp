#include "importer/head_weights.h"

#include <cmath>
#include <set>

#include "importer/seeded_values.h"
#include "runtime/io/tensor_io.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

ValueScale initial_scale(const std::string& name, const std::vector<int64_t>& shape) {
  if (name.rfind("tokens.", 0) == 0) return {0.0f, 1.0f};
  if (shape.size() == 2) return {0.0f, std::sqrt(3.0f / static_cast<float>(shape[1]))};
  if (ends_with(name, ".weight")) return {1.0f, 0.0f};  // a norm's gain
  return {0.0f, 0.0f};                                  // a bias
}

BytesProducer seeded_producer(const std::string& name, const std::vector<int64_t>& shape, uint64_t seed) {
  return [name, shape, seed](const ByteSink& sink) {
    produce_seeded_values(name, element_count(shape), initial_scale(name, shape), DType::kF32, seed, sink);
  };
}

}  // namespace

std::string seeded_heads_origin(uint64_t seed) { return "seed=" + std::to_string(seed); }

std::shared_ptr<HeadWeights> init_head_weights(const LoopSpec& spec, int64_t hidden, uint64_t seed) {
  auto w = std::make_shared<HeadWeights>();
  for (const auto& [name, shape] : head_tensor_shapes(spec, hidden)) {
    std::vector<float> values;
    values.reserve(static_cast<size_t>(element_count(shape)));
    seeded_producer(name, shape, seed)([&](std::span<const std::byte> chunk) {
      const auto* f = reinterpret_cast<const float*>(chunk.data());
      values.insert(values.end(), f, f + chunk.size() / sizeof(float));
    });
    w->tensors[name] = HostTensor::floats(shape, std::move(values));
  }
  w->origin = seeded_heads_origin(seed);
  return w;
}

void register_seeded_head_weights(Graph& graph, const LoopSpec& spec, int64_t hidden, uint64_t seed) {
  for (const auto& [name, shape] : head_tensor_shapes(spec, hidden)) {
    WeightRef ref{DType::kF32, shape, {}, nullptr, seeded_producer(name, shape, seed)};
    graph.add_weight(name, std::move(ref));
  }
}

std::shared_ptr<HeadWeights> load_head_weights(const LoopSpec& spec, int64_t hidden, const std::string& path) {
  return checked_head_weights(spec, hidden, read_tensor_file(path), path);
}

std::shared_ptr<HeadWeights> checked_head_weights(const LoopSpec& spec, int64_t hidden, std::map<std::string, HostTensor> given, const std::string& path) {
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
