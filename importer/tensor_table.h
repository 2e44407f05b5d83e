// One declarative table of decoder tensors per architecture: canonical name <-> Hugging Face name,
// the shape the config implies, and whether the tensor must be present. The same table drives
// loading, inspection, synthesis and (later) saving, so they cannot disagree.
//
// Canonical names are the Qwen3/Llama names rooted at "model." (model.layers.3.self_attn.q_proj.weight);
// an architecture only changes the prefix (Qwen3-VL keeps its decoder under model.language_model.).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "importer/hf_config.h"

namespace loopvla {

enum class TensorGroup : uint8_t { kEmbedding, kAttention, kMlp, kNorm, kLmHead, kVision, kCount };
inline constexpr const char* kTensorGroupNames[] = {"embedding", "attention", "mlp", "norm", "lm_head", "vision"};
static_assert(std::size(kTensorGroupNames) == static_cast<size_t>(TensorGroup::kCount));

struct TensorSpec {
  std::string name;     // canonical
  std::string hf_name;  // as stored in the checkpoint
  std::vector<int64_t> shape;
  TensorGroup group = TensorGroup::kAttention;
  int64_t layer = -1;   // -1 for tensors outside the layer stack
  bool required = true;
};

// Every tensor the decoder described by `config` may hold, in a stable order.
std::vector<TensorSpec> decoder_tensor_table(const DecoderConfig& config);

// The HF name for a canonical one under this architecture's prefix.
std::string hf_tensor_name(Architecture arch, const std::string& canonical);

// Tensors HF checkpoints carry that hold nothing we need (stale RoPE buffers); skipped with a note.
bool is_ignorable_leftover(const std::string& hf_name);

// The vision tower of a VLM checkpoint: kept, counted, not part of the decoder graph.
bool is_vision_tensor(Architecture arch, const std::string& hf_name);

}  // namespace loopvla
