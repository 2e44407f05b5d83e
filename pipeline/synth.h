// `loopvla synth`: a Hugging Face checkpoint directory with seeded random weights and a matching
// config.json, for tests, demos and benchmarks at real shapes without downloading anything.
#pragma once

#include <cstdint>
#include <string>

#include "importer/hf_config.h"
#include "runtime/dtype.h"

namespace loopvla {

// Presets: tiny (quick tests), small (realistic proportions), qwen3-vl-2b (the real text decoder
// shapes of Qwen3-VL-2B-Instruct). `arch` overrides the preset's architecture when given:
// qwen3 | qwen2 | llama | qwen3-vl. `layers` > 0 overrides the preset's decoder layer count (every
// other shape stays the preset's: one Qwen3-VL-2B layer for benchmarks); 0 keeps it.
ModelConfig synth_preset_config(const std::string& preset, const std::string& arch = "", int64_t layers = 0);

struct SynthOptions {
  DType dtype = DType::kBF16;  // BF16, F16 or F32
  uint64_t seed = 0;
};

// Writes config.json and model.safetensors into `directory` (created if absent). Values depend only
// on (seed, tensor name): each tensor is generated and streamed to disk on its own.
void write_synthetic_checkpoint(const ModelConfig& config, const SynthOptions& options, const std::string& directory);

}  // namespace loopvla
