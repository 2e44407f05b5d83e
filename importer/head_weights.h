// The learnable tokens and head weights of a LoopVLA model (names and shapes:
// passes/loop_spec.h head_tensor_shapes), either initialized from a seed or loaded from a file.
//
// Seeded initialization (untrained heads; the file's metadata says so): each tensor's values come
// from SplitMix64(seed ^ FNV-1a(name)) uniform draws u in [-1, 1) (importer/seeded_values.h):
//   2-D weights  u * sqrt(3 / fan_in)   (variance 1 / fan_in)
//   norm gains   1;  biases 0
//   tokens.*     u                       (like the synthetic embeddings)
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>

#include "graph/ir.h"
#include "passes/loop_spec.h"
#include "runtime/host_tensor.h"

namespace loopvla {

struct HeadWeights {
  std::map<std::string, HostTensor> tensors;  // f32
  bool trained = false;
  std::string origin;  // "seed=S" or the file path
};

// The seeded initialization, materialized (a heads file to train from, tests).
std::shared_ptr<HeadWeights> init_head_weights(const LoopSpec& spec, int64_t hidden, uint64_t seed);
// The same values registered as generated weights (WeightRef::produce): produced chunk by chunk while
// the model file is written, never held (a 2B model's heads are 300 MB of f32).
void register_seeded_head_weights(Graph& graph, const LoopSpec& spec, int64_t hidden, uint64_t seed);
std::string seeded_heads_origin(uint64_t seed);  // "seed=S", the metadata's heads_origin
// Every documented tensor must be present with its shape; missing, extra and mis-shaped tensors
// are errors naming them.
std::shared_ptr<HeadWeights> load_head_weights(const LoopSpec& spec, int64_t hidden, const std::string& path);
// The same checks over tensors already in memory (a training run's heads, renamed); `origin` names
// them in errors and in the metadata's heads_origin.
std::shared_ptr<HeadWeights> checked_head_weights(const LoopSpec& spec, int64_t hidden, std::map<std::string, HostTensor> given, const std::string& origin);
// Adds the tensors to the graph's weight table (the graph keeps `weights` alive).
void register_head_weights(Graph& graph, std::shared_ptr<const HeadWeights> weights);

}  // namespace loopvla
