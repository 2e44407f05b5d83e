#include "pipeline/policy_prompt.h"

#include "graph/rewrite.h"
#include "pipeline/preprocess.h"
#include "runtime/error.h"
#include "runtime/tokenizer/qwen3_vl_prompt.h"

namespace loopvla {
namespace {

// The placeholders of the token_positions node named `name` (attach_heads places them); none for
// a model without heads.
tokenizer::Placeholders placeholders_of(const Graph& graph, const std::string& name) {
  tokenizer::Placeholders found;
  for_each_node(graph, [&](ValueId id) {
    const Node& node = graph.node(id);
    if (node.kind != OpKind::kTokenPositions || node.name != name) return;
    found.ids = attr_ints(node, "token_ids");
    found.count = attr_int(node, "count");
  });
  return found;
}

std::vector<int64_t> image_pad_counts(const HostTensor& grid_thw, int64_t merge) {
  if (grid_thw.shape.size() != 2 || grid_thw.shape[1] != 3) throw InputError("image_grid_thw must be [images, 3]");
  std::vector<int64_t> pads;
  for (int64_t i = 0; i < grid_thw.shape[0]; ++i) {
    const int64_t t = grid_thw.i64[static_cast<size_t>(3 * i)], h = grid_thw.i64[static_cast<size_t>(3 * i + 1)],
                  w = grid_thw.i64[static_cast<size_t>(3 * i + 2)];
    if (t <= 0 || h % merge != 0 || w % merge != 0) {
      throw InputError("image_grid_thw row " + std::to_string(i) + ": grid sides must be multiples of the merge size " + std::to_string(merge));
    }
    pads.push_back(t * h * w / (merge * merge));
  }
  return pads;
}

}  // namespace

std::map<std::string, HostTensor> image_file_inputs(const std::string& assets_dir, const std::vector<std::string>& image_files) {
  PreprocessRequest request;
  request.model_dir = assets_dir;
  request.images = image_files;
  return preprocess_request_tensors(request);
}

HostTensor instruction_input_ids(const Graph& graph, const std::string& assets_dir, const std::string& instruction,
                                 const HostTensor* image_grid_thw) {
  const tokenizer::Tokenizer words = tokenizer::Tokenizer::load(assets_dir);
  tokenizer::PolicyPrompt prompt;
  if (image_grid_thw != nullptr) prompt.image_pads = image_pad_counts(*image_grid_thw, read_preprocessor_config(assets_dir).merge_size);
  prompt.action = placeholders_of(graph, "place.action_positions");
  prompt.sufficiency = placeholders_of(graph, "place.sufficiency_positions");
  const std::vector<int32_t> ids = tokenizer::policy_input_ids(words, instruction, prompt);
  return HostTensor::ints({static_cast<int64_t>(ids.size())}, std::vector<int64_t>(ids.begin(), ids.end()));
}

}  // namespace loopvla
