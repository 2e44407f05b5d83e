// policy_set_instruction (runtime/policy_api.h) for runtimes generated with a tokenizer: the
// instruction to input_ids and position_ids as `loopvla run --instruction` computes them.
// Compiled against the model's policy.h, only in projects whose policy.h defines POLICY_HAS_INSTRUCTION.
#include "runtime/policy_instruction.h"

#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string_view>

#include "policy.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"
#include "runtime/policy_model.h"
#include "runtime/positions.h"

namespace loopvla::policy {

struct InstructionState {
  tokenizer::Tokenizer words;
  InstructionRule rule;
  int input_ids = -1, position_ids = -1;  // indices into kModel.inputs (-1: not an input)
  int64_t position_rank = 0;
  std::vector<int64_t> ids;        // the last prompt's input_ids, capacity POLICY_MAX_SEQ_LEN
  std::vector<int64_t> positions;  // its position_ids, capacity 3 * POLICY_MAX_SEQ_LEN
};

namespace {

std::string read_text(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError("cannot read " + path.string() + " (the tokenizer the runtime was generated with belongs beside weights.bin)");
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

int input_index(const char* name) {
  for (size_t i = 0; i < kModel.inputs.size(); ++i) {
    if (std::string_view(kModel.inputs[i].name) == name) return static_cast<int>(i);
  }
  return -1;
}

// image_grid_thw of the compiled views, for position_ids_for (M-RoPE needs each image's grid).
HostTensor compiled_grids() {
#ifdef POLICY_IMAGE_GRIDS
  std::vector<int64_t> grids = POLICY_IMAGE_GRIDS;
  const auto images = static_cast<int64_t>(grids.size() / 3);
  return HostTensor::ints({images, 3}, std::move(grids));
#else
  return HostTensor::ints({0, 3}, {});
#endif
}

void set_instruction(InstructionState& s, policy_inputs& in, const std::string& instruction) {
  const std::vector<int32_t> ids = tokenizer::policy_input_ids(s.words, instruction_text(s.rule, instruction), s.rule.prompt);
  if (static_cast<int64_t>(ids.size()) > POLICY_MAX_SEQ_LEN) {
    throw InputError("the prompt of this instruction has " + std::to_string(ids.size()) + " tokens, above the " + std::to_string(POLICY_MAX_SEQ_LEN) +
                     " the runtime was generated for (codegen --max-seq-len)");
  }
  s.ids.assign(ids.begin(), ids.end());  // within the capacity reserved at open
  if (s.position_ids >= 0) {
    std::map<std::string, HostTensor> inputs;
    inputs["input_ids"] = HostTensor::ints({static_cast<int64_t>(s.ids.size())}, s.ids);
    if (!s.rule.prompt.image_pads.empty()) inputs["image_grid_thw"] = compiled_grids();
    const HostTensor positions = position_ids_for(inputs, s.position_rank, POLICY_IMAGE_TOKEN_ID, POLICY_SPATIAL_MERGE);
    s.positions.assign(positions.i64.begin(), positions.i64.end());
    set_input(in, s.position_ids, s.positions.data());
  }
  set_input(in, s.input_ids, s.ids.data());
  in.seq_len = static_cast<int64_t>(s.ids.size());
}

}  // namespace

std::string instruction_text(const InstructionRule& rule, const std::string& instruction) {
  static constexpr std::string_view kKey = "{instruction}";
  const std::string wrapped = instruction + rule.instruction_suffix;
  std::string text = rule.prompt_template;
  for (size_t at = text.find(kKey); at != std::string::npos; at = text.find(kKey, at + wrapped.size())) text.replace(at, kKey.size(), wrapped);
  return text;
}

std::shared_ptr<InstructionState> open_instruction(const char* weights_path) {
  const std::filesystem::path path = std::filesystem::path(weights_path).parent_path() / "tokenizer.json";
  auto state = std::make_shared<InstructionState>(InstructionState{tokenizer::Tokenizer::from_json(read_text(path), path.string()), instruction_rule(), -1, -1, 0, {}, {}});
  state->input_ids = input_index("input_ids");
  if (state->input_ids < 0) throw InputError("policy_set_instruction: the model takes no input_ids");
  state->position_ids = input_index("position_ids");
  if (state->position_ids >= 0) state->position_rank = kModel.inputs[static_cast<size_t>(state->position_ids)].rank;
  state->ids.reserve(POLICY_MAX_SEQ_LEN);
  state->positions.reserve(3 * POLICY_MAX_SEQ_LEN);
  return state;
}

}  // namespace loopvla::policy

extern "C" int policy_set_instruction(policy_handle* h, policy_inputs* in, const char* utf8) {
  if (h == nullptr) return 1;
  if (in == nullptr || utf8 == nullptr) return h->fail("policy_set_instruction: inputs and the instruction must not be null");
  if (h->instruction == nullptr) return h->fail("policy_set_instruction: the handle has no tokenizer");
  try {
    loopvla::policy::set_instruction(*h->instruction, *in, utf8);
    return 0;
  } catch (const std::exception& e) {
    return h->fail("instruction: %s", e.what());
  }
}
