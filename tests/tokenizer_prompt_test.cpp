// The Qwen3-VL policy prompt (runtime/tokenizer/qwen3_vl_prompt.h) against the prompts recorded
// in cases.jsonl (rendered by Qwen3-VL's chat template and the HF processor, tokenized by
// Hugging Face), and `loopvla tokenize` end to end.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>

#include "runtime/error.h"
#include "runtime/tokenizer/qwen3_vl_prompt.h"
#include "tests/test_util.h"
#include "tests/tokenizer_test_util.h"

namespace loopvla {
namespace {

using tokenizer::PolicyPrompt;

constexpr std::string_view kHeader = "<|im_start|>user\n";
constexpr std::string_view kFooter = "<|im_end|>\n<|im_start|>assistant\n";

size_t count(std::string_view text, std::string_view what) {
  size_t n = 0;
  for (size_t at = text.find(what); at != std::string_view::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// The recorded Qwen3-VL user prompts: each is re-rendered from its instruction and pad counts.
TEST(Qwen3VlPrompt, RendersEveryRecordedPolicyPrompt) {
  int checked = 0;
  for (const auto& c : test::tokenizer_cases("cases.jsonl")) {
    const std::string text = c["text"];
    if (text.rfind(kHeader, 0) != 0 || text.find("<|vision_start|>") == std::string::npos) continue;
    ASSERT_TRUE(text.ends_with(kFooter)) << c["what"];
    // Pads per image, read off the recorded text.
    std::vector<int64_t> pads;
    size_t at = kHeader.size();
    while (text.compare(at, 16, "<|vision_start|>") == 0) {
      const size_t end = text.find("<|vision_end|>", at);
      pads.push_back(static_cast<int64_t>(count(std::string_view(text).substr(at, end - at), "<|image_pad|>")));
      at = end + 14;
    }
    const std::string instruction = text.substr(at, text.size() - kFooter.size() - at);
    EXPECT_EQ(tokenizer::render_qwen3_vl_prompt(instruction, pads), text) << c["what"];
    const PolicyPrompt plain{pads, {}, {}};
    EXPECT_EQ(tokenizer::policy_input_ids(test::qwen3_tokenizer(), instruction, plain), c["ids"].get<std::vector<int32_t>>())
        << c["what"];
    ++checked;
  }
  EXPECT_EQ(checked, 6);
}

TEST(Qwen3VlPrompt, TheLiberoPromptHasItsActionTokensAt162To169) {
  const std::string instruction =
      "Your task is put both the alphabet soup and the tomato sauce in the basket Please predict the next 8 robot "
      "actions: <action>🔍🔍🔍🔍🔍🔍🔍🔍<action>.. To identify the key objects for your task. Locate their bounding "
      "boxes in [x1,y1,x2,y2] format.";
  // StarVLA's profile: the action placeholders are in the text, three loop tokens go last.
  const PolicyPrompt starvla{{64, 64}, {{146663}, 8}, {{140000, 140001, 140002}, 3}};
  const auto ids = tokenizer::policy_input_ids(test::qwen3_tokenizer(), instruction, starvla);
  ASSERT_EQ(ids.size(), 205u + 3u);
  for (size_t i = 0; i < ids.size(); ++i) EXPECT_EQ(ids[i] == 146663, i >= 162 && i <= 169) << "position " << i;
  EXPECT_EQ(std::vector<int32_t>(ids.end() - 3, ids.end()), (std::vector<int32_t>{140000, 140001, 140002}));
}

TEST(Qwen3VlPrompt, AbsentPlaceholdersAreAppendedActionThenSufficiency) {
  const PolicyPrompt paper{{49}, {{151934}, 8}, {{151935}, 3}};  // the defaults vocab-2, vocab-1
  const auto plain = tokenizer::policy_input_ids(test::qwen3_tokenizer(), "open the drawer", {{49}, {}, {}});
  const auto ids = tokenizer::policy_input_ids(test::qwen3_tokenizer(), "open the drawer", paper);
  ASSERT_EQ(ids.size(), plain.size() + 11);
  EXPECT_TRUE(std::equal(plain.begin(), plain.end(), ids.begin()));
  EXPECT_EQ(std::count(ids.end() - 11, ids.end() - 3, 151934), 8);
  EXPECT_EQ(std::count(ids.end() - 3, ids.end(), 151935), 3);
  EXPECT_EQ(std::count(ids.begin(), ids.end(), 151655), 49);  // <|image_pad|>
}

TEST(Qwen3VlPrompt, AWrongPlaceholderCountOrPadCountIsANamedError) {
  const PolicyPrompt wants8{{}, {{146663}, 8}, {}};
  try {
    tokenizer::policy_input_ids(test::qwen3_tokenizer(), "<action>🔍🔍🔍<action>", wants8);
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("holds 3 action placeholder tokens, the model wants 8"), std::string::npos) << e.what();
  }
  const std::vector<int64_t> zero = {0};
  EXPECT_THROW(tokenizer::render_qwen3_vl_prompt("x", zero), InputError);
}

TEST(TokenizeCommand, PrintsIdsJsonAndDecodes) {
  const std::string dir = test::qwen3_tokenizer_dir();
  const auto plain = test::run_cli("tokenize " + dir + " --text 'pick up the black bowl'");
  ASSERT_EQ(plain.exit_code, 0) << plain.output;
  EXPECT_EQ(plain.output, "29245,705,279,3691,19212\n");
  const auto json = test::run_cli("tokenize " + dir + " --json --text 'a  b'");
  ASSERT_EQ(json.exit_code, 0) << json.output;
  const auto parsed = nlohmann::json::parse(json.output);
  EXPECT_EQ(parsed["ids"], nlohmann::json({64, 220, 293}));
  EXPECT_EQ(parsed["tokens"], nlohmann::json({"a", "Ġ", "Ġb"}));
  const auto decoded = test::run_cli("tokenize " + dir + " --decode 151644,872,198,29245 --skip-special-tokens");
  ASSERT_EQ(decoded.exit_code, 0) << decoded.output;
  EXPECT_EQ(decoded.output, "user\npick\n");
}

TEST(TokenizeCommand, TextFileKeepsItsTrailingNewline) {
  test::ScratchDir dir;
  std::ofstream(dir.file("instruction.txt"), std::ios::binary) << "open the drawer\n";
  const auto r = test::run_cli("tokenize " + test::qwen3_tokenizer_dir() + " --text-file " + dir.file("instruction.txt"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(r.output, "2508,279,26482,198\n");
}

TEST(TokenizeCommand, BadInputExitsTwoWithANamedError) {
  const std::string dir = test::qwen3_tokenizer_dir();
  const auto no_text = test::run_cli("tokenize " + dir);
  EXPECT_EQ(no_text.exit_code, 2);
  EXPECT_NE(no_text.output.find("exactly one of --text"), std::string::npos) << no_text.output;
  const auto bad_utf8 = test::run_cli("tokenize " + dir + " --text \"$(printf 'ab\\377')\"");
  EXPECT_EQ(bad_utf8.exit_code, 2);
  EXPECT_NE(bad_utf8.output.find("not valid UTF-8 (byte 2)"), std::string::npos) << bad_utf8.output;
  const auto bad_id = test::run_cli("tokenize " + dir + " --decode 1,999999");
  EXPECT_EQ(bad_id.exit_code, 2);
  EXPECT_NE(bad_id.output.find("id 999999 has no token"), std::string::npos) << bad_id.output;
  const auto no_dir = test::run_cli("tokenize /nonexistent --text x");
  EXPECT_EQ(no_dir.exit_code, 2);
  EXPECT_NE(no_dir.output.find("/nonexistent"), std::string::npos) << no_dir.output;
}

}  // namespace
}  // namespace loopvla
