// `loopvla convert`: an HF decoder checkpoint -> a LoopVLA loop-form file. The pipeline is the
// decoder graph followed by the "convert" pass list (passes/pass_manager.h: truncate, loopify,
// attach_heads, which does nothing with --no-heads, and dce); the retained weights are streamed
// from the mapped checkpoint into the output.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "passes/loop_spec.h"
#include "passes/pass_manager.h"
#include "runtime/positions.h"

namespace loopvla {

struct ConvertOptions {
  LoopSpec spec;
  std::string heads_path;  // trained heads; empty: seeded initialization
  uint64_t seed = 0;
  int64_t seq_bound = 0;  // 0: the source's max_position_embeddings
  PassOptions passes;     // verification, dumps and timings of the pipeline
  // Qwen3-VL: the camera images' grids (t, h, w in patches). The file then holds the vision tower
  // for them and takes pixel_values; DeepStack's layers must all be anchors.
  std::vector<ImageGrid> image_grids;
};

struct DecoderCheckpoint;

// The conversion passes' parameters for this checkpoint: the spec validated against the source and
// resolved, and the head weights (trained from options.heads_path, else seeded) to register.
PassContext conversion_context(const DecoderCheckpoint& checkpoint, const ConvertOptions& options);

// Returns the loopvla.config written into the file.
nlohmann::json convert_checkpoint(const std::string& hf_dir, const std::string& out_path, const ConvertOptions& options);

}  // namespace loopvla
