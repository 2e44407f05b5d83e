// Words in, for generated runtimes whose model carries a tokenizer (policy.h defines
// POLICY_HAS_INSTRUCTION): policy_set_instruction (runtime/policy_api.h) turns a UTF-8 instruction
// into the step's input_ids (and position_ids) exactly as `loopvla run --instruction` does
// (pipeline/policy_prompt.cpp): the model's prompt rule around the instruction, the Qwen3-VL chat
// prompt with one vision block per compiled view, the loop model's placeholders placed.
//
// The rule is model data, emitted by codegen into the project's instruction.cpp; the tokenizer is
// DIR/tokenizer.json beside weights.bin, read once at policy_open. Compiled only into projects that
// have it (it needs PCRE2 and utf8proc through runtime/tokenizer).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "runtime/tokenizer/qwen3_vl_prompt.h"

namespace loopvla::policy {

// How an instruction becomes the prompt's text: every "{instruction}" in `prompt_template` is
// replaced by instruction + instruction_suffix (Python's str.replace, as StarVLA's LoopOFT does);
// the paper profile's template is "{instruction}" with no suffix, i.e. the instruction itself.
struct InstructionRule {
  std::string prompt_template = "{instruction}";
  std::string instruction_suffix;
  tokenizer::PolicyPrompt prompt;  // image pads per compiled view, action and sufficiency placeholders
};

// Defined by the project's generated instruction.cpp.
InstructionRule instruction_rule();

// The prompt text of `instruction` under `rule`.
std::string instruction_text(const InstructionRule& rule, const std::string& instruction);

// The tokenizer, the rule and the buffers the step's input_ids and position_ids live in (sized
// for POLICY_MAX_SEQ_LEN at open, so repeated instructions never grow them).
struct InstructionState;

// Reads tokenizer.json from the folder of `weights_path`. Throws InputError naming the file when
// it is missing or malformed.
std::shared_ptr<InstructionState> open_instruction(const char* weights_path);

}  // namespace loopvla::policy
