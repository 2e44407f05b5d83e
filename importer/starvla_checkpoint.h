// A StarVLA LoopOFT checkpoint as a decoder checkpoint plus trained heads. The run's state dict
// supplies every weight; the base Hugging Face model directory only its config.json (with
// num_hidden_layers = 4 + L: the run holds only the anchors and the loop block).
//
// Names (the LoopOFT module's state dict):
//   qwen_vl_interface.model.model.language_model.*   -> model.language_model.*
//   qwen_vl_interface.model.model.visual.*           -> model.visual.*
//   qwen_vl_interface.model.lm_head.weight           -> lm_head.weight (tied: must equal the embedding)
//   ...language_model.halting_projector.{0,1,3}      -> heads.sufficiency.{fc1,norm,fc2}
//   action_model.model.{layer_norm1,fc1,mlp_resnet_blocks.B.ffn.{0,1},layer_norm2,fc2}
//                                                    -> heads.action.{in_norm,in_proj,blocks.B.{norm,proj},out_norm,out_proj}
//   qwen_vl_interface.teacher_model.*                -> ignored (training only), with a note
// tokens.action / tokens.sufficiency are the fine-tuned embedding rows of the placeholder ids (LoopOFT
// feeds the vocabulary embeddings of 🔍 and of its loop tokens; the placement then changes nothing).
#pragma once

#include <memory>
#include <string>

#include "importer/checkpoint.h"
#include "importer/head_weights.h"
#include "importer/starvla_run.h"
#include "passes/loop_spec.h"

namespace loopvla {

struct StarvlaCheckpoint {
  std::shared_ptr<DecoderCheckpoint> decoder;
  std::shared_ptr<HeadWeights> heads;
};

// `spec` is the resolved conversion spec (placeholder ids filled in).
StarvlaCheckpoint open_starvla_checkpoint(const StarvlaRun& run, const std::string& base_dir, const LoopSpec& spec);

}  // namespace loopvla
