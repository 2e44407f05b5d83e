// The Qwen byte-level BPE tokenizer against Hugging Face `tokenizers` 0.23.2's recorded output
// (tests/data/tokenizer-qwen3: cases.jsonl, decode_cases.jsonl), in both merge spellings, and
// its named errors for broken tokenizer.json files.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "runtime/error.h"
#include "runtime/tokenizer/tokenizer.h"
#include "tests/tokenizer_test_util.h"

namespace loopvla {
namespace {

using tokenizer::Tokenizer;

std::vector<int32_t> ids_of(const nlohmann::json& j) { return j.get<std::vector<int32_t>>(); }

TEST(Tokenizer, LoadsTheQwen3Vocabulary) {
  const Tokenizer& t = test::qwen3_tokenizer();
  EXPECT_EQ(t.vocab_size(), 151669u);  // 151,643 BPE tokens + 26 added tokens
  EXPECT_EQ(t.added_tokens().size(), 26u);
  EXPECT_EQ(t.token_to_id("<|image_pad|>"), 151655);
  EXPECT_EQ(t.token_to_id("Ġthe"), 279);
  EXPECT_EQ(t.id_to_token(146663), "ðŁĶį");  // 🔍, StarVLA's action placeholder
  EXPECT_FALSE(t.token_to_id("no such token").has_value());
}

void expect_all_cases(const Tokenizer& t, const char* spelling) {
  int checked = 0;
  for (const auto& c : test::tokenizer_cases("cases.jsonl")) {
    const std::string text = c["text"];
    const auto ids = t.encode(text);
    EXPECT_EQ(ids, ids_of(c["ids"])) << spelling << ": " << c["what"].get<std::string>();
    std::vector<std::string> tokens;
    for (int32_t id : ids) tokens.push_back(t.id_to_token(id));
    EXPECT_EQ(tokens, c["tokens"].get<std::vector<std::string>>()) << c["what"].get<std::string>();
    ++checked;
  }
  EXPECT_EQ(checked, 54);
}

TEST(Tokenizer, EncodesEveryCaseLikeHuggingFace) { expect_all_cases(test::qwen3_tokenizer(), "pair merges"); }

TEST(Tokenizer, EncodesEveryCaseWithStringMerges) {
  expect_all_cases(test::qwen3_tokenizer_string_merges(), "\"a b\" merges");
}

TEST(Tokenizer, DecodesEveryCaseLikeHuggingFace) {
  const Tokenizer& t = test::qwen3_tokenizer();
  int checked = 0;
  for (const auto& c : test::tokenizer_cases("decode_cases.jsonl")) {
    EXPECT_EQ(t.decode(ids_of(c["ids"]), c["skip_special_tokens"].get<bool>()), c["text"].get<std::string>())
        << c["what"].get<std::string>();
    ++checked;
  }
  EXPECT_EQ(checked, 9);
}

TEST(Tokenizer, RefusesInvalidUtf8WithANamedError) {
  const Tokenizer& t = test::qwen3_tokenizer();
  for (const std::string& bad : {std::string("ab\xff"), std::string("\xc3"), std::string("x\xed\xa0\x80y"),
                                std::string("\xf4\x90\x80\x80"), std::string("\xc0\xaf")}) {
    try {
      t.encode(bad);
      ADD_FAILURE() << "no error for invalid UTF-8";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("not valid UTF-8"), std::string::npos) << e.what();
    }
  }
}

TEST(Tokenizer, DecodeRefusesIdsWithNoToken) {
  const Tokenizer& t = test::qwen3_tokenizer();
  const std::vector<int32_t> padding_row = {279, 151700};  // the models' embeddings go to 151,936
  EXPECT_THROW(t.decode(padding_row), InputError);
  const std::vector<int32_t> negative = {-1};
  EXPECT_THROW(t.decode(negative), InputError);
}

// A minimal byte-level BPE tokenizer.json: the 256 byte tokens, "ab" and one merge.
std::string small_tokenizer_json(const std::string& model_type = "BPE", const std::string& merges = R"([["a", "b"]])",
                                 const std::string& extra_vocab = R"("ab": 256)", const std::string& added = "[]") {
  std::string vocab;
  for (int b = 0; b < 256; ++b) {
    // Byte b's token is the code point bytes_to_unicode gives it; writing it as \u escapes keeps
    // this independent of tokenizer/byte_level.cpp.
    int cp = b;
    if (!((b >= '!' && b <= '~') || (b >= 0xa1 && b <= 0xac) || (b >= 0xae && b <= 0xff))) {
      int extra = 0;
      for (int k = 0; k < b; ++k) {
        if (!((k >= '!' && k <= '~') || (k >= 0xa1 && k <= 0xac) || (k >= 0xae && k <= 0xff))) ++extra;
      }
      cp = 256 + extra;
    }
    char escaped[16];
    std::snprintf(escaped, sizeof(escaped), "\\u%04x", cp);
    vocab += "\"" + std::string(escaped) + "\": " + std::to_string(b) + ", ";
  }
  vocab += extra_vocab;
  return R"({"version": "1.0", "added_tokens": )" + added +
         R"(, "normalizer": {"type": "NFC"}, "pre_tokenizer": {"type": "ByteLevel", "add_prefix_space": false, "use_regex": true},
  "post_processor": null, "decoder": {"type": "ByteLevel"},
  "model": {"type": ")" + model_type + R"(", "dropout": null, "unk_token": null, "vocab": {)" + vocab +
         R"(}, "merges": )" + merges + "}}";
}

std::string load_error(const std::string& json) {
  try {
    Tokenizer::from_json(json, "broken.json");
  } catch (const InputError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(TokenizerLoad, ASmallTokenizerWorksInBothMergeSpellings) {
  for (const char* merges : {R"([["a", "b"]])", R"(["a b"])"}) {
    const Tokenizer t = Tokenizer::from_json(small_tokenizer_json("BPE", merges), "small.json");
    // GPT-2's split: "abc", " ab"; the one merge joins every "ab".
    EXPECT_EQ(t.encode("abc ab"), (std::vector<int32_t>{256, 'c', ' ', 256}));
    const std::vector<int32_t> ids = {256, 'c'};
    EXPECT_EQ(t.decode(ids), "abc");
  }
}

TEST(TokenizerLoad, TruncatedJsonIsANamedError) {
  const std::string json = small_tokenizer_json();
  for (size_t cut : {size_t{0}, size_t{1}, json.size() / 3, json.size() / 2, json.size() - 1}) {
    const std::string error = load_error(json.substr(0, cut));
    EXPECT_NE(error.find("broken.json"), std::string::npos) << error;
    EXPECT_TRUE(error.find("truncated") != std::string::npos || error.find("expected") != std::string::npos ||
                error.find("empty") != std::string::npos)
        << "cut at " << cut << ": " << error;
  }
  EXPECT_NE(load_error(json.substr(0, json.size() / 2)).find("truncated JSON"), std::string::npos);
}

TEST(TokenizerLoad, TheRealFileTruncatedNamesWhere) {
  const std::string json = test::qwen3_json_with_string_merges();
  const std::string error = load_error(json.substr(0, json.size() / 2));
  EXPECT_NE(error.find("truncated JSON"), std::string::npos) << error;
  EXPECT_NE(error.find("model."), std::string::npos) << error;
}

TEST(TokenizerLoad, AMergeOfUnknownTokensIsANamedError) {
  const std::string e1 = load_error(small_tokenizer_json("BPE", R"([["a", "b"], ["zz", "b"]])"));
  EXPECT_NE(e1.find("model.merges[1]"), std::string::npos) << e1;
  EXPECT_NE(e1.find("unknown token 'zz'"), std::string::npos) << e1;
  const std::string e2 = load_error(small_tokenizer_json("BPE", R"(["a b", "b c"])"));
  EXPECT_NE(e2.find("makes the token 'bc'"), std::string::npos) << e2;
  const std::string e3 = load_error(small_tokenizer_json("BPE", R"(["ab"])"));
  EXPECT_NE(e3.find("not two tokens"), std::string::npos) << e3;
}

TEST(TokenizerLoad, DuplicateIdsAreANamedError) {
  const std::string e1 = load_error(small_tokenizer_json("BPE", R"([])", R"("ab": 97)"));
  EXPECT_NE(e1.find("gives id 97 to both"), std::string::npos) << e1;
  const std::string e2 = load_error(small_tokenizer_json("BPE", R"([])", R"("ab": 256, "ab": 257)"));
  EXPECT_NE(e2.find("'ab' appears twice"), std::string::npos) << e2;
  const std::string e3 = load_error(small_tokenizer_json(
      "BPE", "[]", R"("ab": 256)",
      R"([{"id": 300, "content": "<x>", "special": true}, {"id": 300, "content": "<y>", "special": true}])"));
  EXPECT_NE(e3.find("give id 300 twice"), std::string::npos) << e3;
  const std::string e4 = load_error(small_tokenizer_json("BPE", "[]", R"("ab": 256)", R"([{"id": 256, "content": "<x>"}])"));
  EXPECT_NE(e4.find("which model.vocab gives to 'ab'"), std::string::npos) << e4;
}

TEST(TokenizerLoad, UnsupportedConfigurationsAreNamedErrors) {
  EXPECT_NE(load_error(small_tokenizer_json("WordPiece")).find("unsupported model type \"WordPiece\""), std::string::npos);
  EXPECT_NE(load_error(small_tokenizer_json("BPE", "[]", R"("ab": -4)")).find("outside"), std::string::npos);
  std::string no_bytes = small_tokenizer_json();
  const std::string byte_a = "\"\\u0061\": 97";  // byte 97's entry, as small_tokenizer_json spells it
  no_bytes.replace(no_bytes.find(byte_a), byte_a.size(), "\"\\u4e00\": 97");
  EXPECT_NE(load_error(no_bytes).find("no token for byte 97"), std::string::npos) << load_error(no_bytes);
  std::string lowercase = small_tokenizer_json();
  lowercase.replace(lowercase.find(R"({"type": "NFC"})"), 15, R"({"type": "Lowercase"})");
  EXPECT_NE(load_error(lowercase).find("normalizer"), std::string::npos);
  EXPECT_NE(load_error("[1, 2]").find("expected '{'"), std::string::npos);
  EXPECT_NE(load_error(small_tokenizer_json() + " x").find("trailing"), std::string::npos);
}

TEST(TokenizerLoad, MissingDirectoryOrFileIsANamedError) {
  try {
    Tokenizer::load("/nonexistent/tokenizer-dir");
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/tokenizer-dir"), std::string::npos);
  }
}

}  // namespace
}  // namespace loopvla
