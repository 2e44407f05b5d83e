// The one chat-template shape robot policies use with Qwen3-VL-Instruct: a single user message,
// its images first, then the instruction, and the generation prompt; no system message, no think
// block (Qwen3-VL's chat_template.json renders exactly this):
//   <|im_start|>user\n (<|vision_start|><|image_pad|>×P_i<|vision_end|>)_i TEXT<|im_end|>\n<|im_start|>assistant\n
// Each image's <|image_pad|> is repeated P_i times, the image's merged vision-token count
// ((H/patch)·(W/patch)/merge², 64 for a 256×256 view with patch 16 and merge 2), as the HF
// processor does before tokenizing. Then the loop model's placeholders are placed (policy_input_ids).
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "runtime/tokenizer/tokenizer.h"

namespace loopvla::tokenizer {

// The prompt text; `image_pads` holds P_i per image (0 images is a text-only prompt). Throws
// InputError for a non-positive count.
std::string render_qwen3_vl_prompt(std::string_view instruction, std::span<const int64_t> image_pads);

// Where a loop model's learnable tokens go (passes/loop_spec.h: action_token_ids/action_tokens,
// sufficiency_token_ids/sufficiency_tokens). Placeholder k of a kind is ids[k % ids.size()], so
// one id repeats (the defaults vocab-2, vocab-1) and a list of N ids is used once each (StarVLA's
// sufficiency ids 140000-140002).
struct Placeholders {
  std::vector<int64_t> ids;
  int64_t count = 0;
};
struct PolicyPrompt {
  std::vector<int64_t> image_pads;  // merged vision tokens per image
  Placeholders action;
  Placeholders sufficiency;
};

// The input ids of one policy step. Placeholders the instruction already holds stay where they
// are (StarVLA writes its 8 "🔍" action placeholders into the instruction); a kind absent from the
// prompt is appended after it, action placeholders first and sufficiency placeholders last (the
// paper's [vision, text, action, sufficiency] layout). A kind present but with another count than
// the model's is an InputError naming both counts.
std::vector<int32_t> policy_input_ids(const Tokenizer& tokenizer, std::string_view instruction, const PolicyPrompt& prompt);

}  // namespace loopvla::tokenizer
