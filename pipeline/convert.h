// `loopvla convert`: an HF decoder checkpoint -> a LoopVLA loop-form file. The pipeline is the
// decoder graph followed by the "convert" pass list (passes/pass_manager.h: truncate, loopify,
// attach_heads, which does nothing with --no-heads, and dce); the retained weights are streamed
// from the mapped checkpoint into the output.
#pragma once

#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "passes/loop_spec.h"
#include "passes/pass_manager.h"
#include "runtime/positions.h"

namespace loopvla {

struct HeadWeights;

struct ConvertOptions {
  LoopSpec spec;
  std::string heads_path;  // trained heads; empty: seeded initialization
  uint64_t seed = 0;
  int64_t seq_bound = 0;  // 0: the source's max_position_embeddings
  PassOptions passes;     // verification, dumps and timings of the pipeline
  // Qwen3-VL: the camera images' grids (t, h, w in patches). The file then holds the vision tower
  // for them and takes pixel_values; DeepStack's layers must all be anchors.
  std::vector<ImageGrid> image_grids;
  // Trained heads already in memory (a StarVLA run's); takes precedence over heads_path.
  std::shared_ptr<const HeadWeights> trained_heads;
};

// `loopvla convert RUN_DIR --base-model BASE_DIR`: a StarVLA LoopOFT training run
// (importer/starvla_run.h) converted under the starvla profile. L, N, the stop threshold, the chunk
// and the action size come from the run's config.yaml; every weight from its checkpoint; the base
// model directory supplies config.json, the tokenizer and the preprocessor configuration, which the
// output carries (self-contained) with the prompt and the action statistics.
struct StarvlaSource {
  std::string run_dir, base_dir;
  std::string checkpoint;            // empty: the run's highest step
  std::string embodiment = "franka"; // dataset_statistics.json key
  bool recipe_given = false;         // --recipe overrides remaining:<stop_threshold>
  // The cameras' frame size as sent to the policy (the LIBERO client resizes to 224×224) and the
  // views per step: the tower is built for what the base model's preprocessing makes of them.
  int64_t frame_width = 224, frame_height = 224, views = 2;
};

struct DecoderCheckpoint;

// The conversion passes' parameters for this checkpoint: the spec validated against the source and
// resolved, and the head weights (trained from options.heads_path, else seeded) to register.
PassContext conversion_context(const DecoderCheckpoint& checkpoint, const ConvertOptions& options);

// Returns the loopvla.config written into the file.
nlohmann::json convert_checkpoint(const std::string& hf_dir, const std::string& out_path, const ConvertOptions& options);
nlohmann::json convert_starvla_run(const StarvlaSource& source, const std::string& out_path, ConvertOptions options);

}  // namespace loopvla
