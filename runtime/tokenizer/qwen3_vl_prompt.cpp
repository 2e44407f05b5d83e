#include "runtime/tokenizer/qwen3_vl_prompt.h"

#include <algorithm>

#include "runtime/error.h"

namespace loopvla::tokenizer {
namespace {

// Placeholders of one kind: left in place when the prompt has exactly `count`, appended when it
// has none.
void place(std::vector<int32_t>& ids, const Placeholders& kind, const char* name) {
  if (kind.count == 0) return;
  if (kind.ids.empty()) throw InputError(std::string("policy prompt: ") + name + " placeholders have no token id");
  const auto is_placeholder = [&](int32_t id) { return std::find(kind.ids.begin(), kind.ids.end(), id) != kind.ids.end(); };
  const auto present = std::count_if(ids.begin(), ids.end(), is_placeholder);
  if (present == kind.count) return;
  if (present != 0) {
    throw InputError(std::string("policy prompt: the instruction holds ") + std::to_string(present) + " " + name +
                     " placeholder tokens, the model wants " + std::to_string(kind.count));
  }
  for (int64_t k = 0; k < kind.count; ++k) {
    ids.push_back(static_cast<int32_t>(kind.ids[static_cast<size_t>(k) % kind.ids.size()]));
  }
}

}  // namespace

std::string render_qwen3_vl_prompt(std::string_view instruction, std::span<const int64_t> image_pads) {
  std::string text = "<|im_start|>user\n";
  for (size_t i = 0; i < image_pads.size(); ++i) {
    if (image_pads[i] <= 0) {
      throw InputError("policy prompt: image " + std::to_string(i) + " has " + std::to_string(image_pads[i]) +
                       " vision tokens; it needs at least one");
    }
    text += "<|vision_start|>";
    for (int64_t k = 0; k < image_pads[i]; ++k) text += "<|image_pad|>";
    text += "<|vision_end|>";
  }
  text += instruction;
  text += "<|im_end|>\n<|im_start|>assistant\n";
  return text;
}

std::vector<int32_t> policy_input_ids(const Tokenizer& tokenizer, std::string_view instruction, const PolicyPrompt& prompt) {
  std::vector<int32_t> ids = tokenizer.encode(render_qwen3_vl_prompt(instruction, prompt.image_pads));
  place(ids, prompt.action, "action");
  place(ids, prompt.sufficiency, "sufficiency");
  return ids;
}

}  // namespace loopvla::tokenizer
