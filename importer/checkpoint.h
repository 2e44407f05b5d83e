// A Hugging Face decoder checkpoint, opened and checked against its architecture's tensor table:
// missing, unexpected and mis-shaped tensors are errors naming the tensor.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "importer/hf_config.h"
#include "importer/tensor_store.h"
#include "importer/tensor_table.h"

namespace loopvla {

struct DecoderCheckpoint {
  std::string directory;
  ModelConfig config;
  TensorStore store;
  std::vector<TensorSpec> table;                // the specs, in table order
  std::map<std::string, TensorRef> weights;     // canonical name -> tensor (tied lm_head not included)
  std::vector<std::string> vision_tensors;      // HF names of the vision tower
  bool lm_head_stored = false;                  // true when lm_head.weight is in the files
  std::vector<std::string> notes;               // ignored leftovers and similar remarks

  const TensorRef& weight(const std::string& canonical) const;
};

DecoderCheckpoint open_hf_checkpoint(const std::string& directory);
// The same checks over a configuration and tensors (under HF names) from elsewhere, e.g. a training
// run's checkpoint read with its base model's config; `label` stands for the source in errors.
DecoderCheckpoint checkpoint_from_store(const std::string& label, ModelConfig config, TensorStore store);

// Scans every float tensor of the store for NaN or infinity (two threads, raw bits, no copies).
// Throws InputError naming the first bad tensor and element.
void check_tensor_values(const TensorStore& store);

}  // namespace loopvla
