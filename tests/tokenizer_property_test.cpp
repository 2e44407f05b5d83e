// Properties of the tokenizer on generated text, checked against ICU (a Unicode implementation
// independent of the utf8proc and PCRE2 tables the tokenizer uses): decode(encode(s)) == NFC(s),
// the split regex's classes are Unicode's, and arbitrary bytes never crash the encoder.
#include <gtest/gtest.h>

#include <random>
#include <string>

#include <unicode/normalizer2.h>
#include <unicode/uchar.h>
#include <unicode/unistr.h>

#include "runtime/error.h"
#include "runtime/io/utf8.h"
#include "runtime/tokenizer/split_regex.h"
#include "runtime/tokenizer/tokenizer.h"
#include "tests/tokenizer_test_util.h"

namespace loopvla {
namespace {

std::string utf8(UChar32 cp) {
  std::string out;
  icu::UnicodeString(cp).toUTF8String(out);
  return out;
}

std::string icu_nfc(const std::string& text) {
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfc = icu::Normalizer2::getNFCInstance(status);
  EXPECT_TRUE(U_SUCCESS(status));
  const icu::UnicodeString normalized = nfc->normalize(icu::UnicodeString::fromUTF8(text), status);
  std::string out;
  normalized.toUTF8String(out);
  return out;
}

// True when the pattern matches `text`, one character, as a whole: the doubled text then splits
// into two matches (a non-matching character leaves one gap piece).
bool whole_match(const tokenizer::SplitRegex& regex, const std::string& text) {
  std::vector<std::string_view> pieces;
  regex.split(text + text, pieces);
  return pieces.size() == 2;
}

// Code points ICU's Unicode (15) and PCRE2's (14) both have assigned.
bool assigned_by_unicode_14(UChar32 cp) {
  UVersionInfo age;
  u_charAge(cp, age);
  return u_charType(cp) != U_UNASSIGNED && age[0] <= 14;
}

TEST(TokenizerRegex, BackslashSIsUnicodeWhiteSpace) {
  const tokenizer::SplitRegex s("\\s", "test");
  int white = 0;
  for (UChar32 cp = 1; cp <= 0x10ffff; ++cp) {
    if (cp >= 0xd800 && cp <= 0xdfff) continue;
    const bool expected = u_hasBinaryProperty(cp, UCHAR_WHITE_SPACE);
    ASSERT_EQ(whole_match(s, utf8(cp)), expected) << "U+" << std::hex << cp;
    white += expected;
  }
  EXPECT_EQ(white, 25);
}

TEST(TokenizerRegex, LettersAndNumbersAreTheUnicodeCategories) {
  const tokenizer::SplitRegex letter("\\p{L}", "test"), number("\\p{N}", "test");
  for (UChar32 cp = 1; cp <= 0x10ffff; ++cp) {
    if ((cp >= 0xd800 && cp <= 0xdfff) || !assigned_by_unicode_14(cp)) continue;
    const int8_t type = u_charType(cp);
    const bool is_letter = type == U_UPPERCASE_LETTER || type == U_LOWERCASE_LETTER || type == U_TITLECASE_LETTER ||
                           type == U_MODIFIER_LETTER || type == U_OTHER_LETTER;
    const bool is_number = type == U_DECIMAL_DIGIT_NUMBER || type == U_LETTER_NUMBER || type == U_OTHER_NUMBER;
    ASSERT_EQ(whole_match(letter, utf8(cp)), is_letter) << "U+" << std::hex << cp;
    ASSERT_EQ(whole_match(number, utf8(cp)), is_number) << "U+" << std::hex << cp;
  }
}

TEST(TokenizerRegex, BackslashSIsRewrittenInAndOutOfClasses) {
  EXPECT_EQ(tokenizer::translate_oniguruma_pattern(R"(\s+(?!\S)|[^\s\p{L}])", "t"),
            R"([\t-\r\x{85}\p{Z}]+(?![^\t-\r\x{85}\p{Z}])|[^\t-\r\x{85}\p{Z}\p{L}])");
  EXPECT_EQ(tokenizer::translate_oniguruma_pattern(R"([]\s] \\s)", "t"), R"([]\t-\r\x{85}\p{Z}] \\s)");
  EXPECT_THROW(tokenizer::translate_oniguruma_pattern(R"([\S])", "t"), InputError);
  EXPECT_THROW(tokenizer::SplitRegex("(unclosed", "t"), InputError);
}

// Random text from pools that stress each part of the pipeline.
class TextGenerator {
 public:
  explicit TextGenerator(uint64_t seed) : rng_(seed) {}

  std::string next() {
    std::string s;
    const int parts = pick(1, 12);
    for (int i = 0; i < parts; ++i) s += part();
    return s;
  }

 private:
  int pick(int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng_); }

  std::string part() {
    static const std::vector<std::string> pool = {
        "pick up", " the", "robot", "ARM's", "'ll", "ﬁ", "①", "½", "١٢٣", "४", "é", "é", "Å", "Å", "각",
        "\xe1\x84\x80\xe1\x85\xa1", "把黑色的碗", "ロボット", "Привет", "Γειά", "مرحبا", "שלום", "🔍", "🤖",
        "👨\u200d👩\u200d👧", "🇯🇵", "👍🏽", "1️⃣", "\xcc\x81", "\t", "\n", "\r\n", " ", "   ", "\u3000", "\xc2\xa0",
        "\xc2\x85", "\xef\xbb\xbf", "\u200b", "\u2028", ".", "!!", "(x)", "<|im_start|>", "<|im_end|>", "<think>",
        "<|image_pad|>", "<|im_start|", "x=0.125", "\x7f", std::string(1, '\0')};
    switch (pick(0, 3)) {
      case 0: return pool[static_cast<size_t>(pick(0, static_cast<int>(pool.size()) - 1))];
      case 1: return std::string(static_cast<size_t>(pick(1, 6)), " \t\n"[pick(0, 2)]);
      case 2: return std::to_string(pick(0, 1 << 30));
      default: {  // a long word, or a random code point
        if (pick(0, 1) == 0) return std::string(static_cast<size_t>(pick(20, 300)), "abz"[pick(0, 2)]);
        UChar32 cp;
        do cp = pick(1, 0x10ffff);
        while (cp >= 0xd800 && cp <= 0xdfff);
        return utf8(cp);
      }
    }
  }

  std::mt19937_64 rng_;
};

TEST(TokenizerProperty, DecodeOfEncodeIsTheNfcText) {
  const tokenizer::Tokenizer& t = test::qwen3_tokenizer();
  TextGenerator gen(15);
  for (int i = 0; i < 3000; ++i) {
    const std::string s = gen.next();
    const auto ids = t.encode(s);
    // Added tokens are cut out before NFC; they end in '>', which composes with nothing, so the
    // whole text's NFC is the reference.
    ASSERT_EQ(t.decode(ids), icu_nfc(s)) << "case " << i << ": " << s;
  }
}

TEST(TokenizerProperty, ArbitraryBytesGiveIdsOrANamedError) {
  const tokenizer::Tokenizer& t = test::qwen3_tokenizer();
  std::mt19937_64 rng(7);
  int refused = 0;
  for (int i = 0; i < 3000; ++i) {
    std::string s(static_cast<size_t>(rng() % 40), '\0');
    for (char& c : s) c = static_cast<char>(rng() % 4 == 0 ? rng() : 0x20 + rng() % 0x60);
    try {
      const auto ids = t.encode(s);
      ASSERT_FALSE(first_invalid_utf8(s).has_value());
      ASSERT_EQ(t.decode(ids), icu_nfc(s));
    } catch (const InputError& e) {
      ASSERT_TRUE(first_invalid_utf8(s).has_value()) << e.what();
      ++refused;
    }
  }
  EXPECT_GT(refused, 100);  // the generator does make invalid UTF-8
}

TEST(TokenizerProperty, LossyDecodingReplacesMaximalSubparts) {
  // Unicode 15 §3.9, table 3-8, and Python's bytes.decode("utf-8", "replace") agree on this.
  EXPECT_EQ(utf8_lossy("\x61\xF1\x80\x80\xE1\x80\xC2\x62\x80\x63\x80\xBF\x64"),
            "a\xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD" "b\xEF\xBF\xBD" "c\xEF\xBF\xBD\xEF\xBF\xBD" "d");
  EXPECT_EQ(utf8_lossy("\xed\xa0\x80"), "\xEF\xBF\xBD\xEF\xBF\xBD\xEF\xBF\xBD");  // a surrogate: 3
  EXPECT_EQ(utf8_lossy("\xf0\x9f\x94"), "\xEF\xBF\xBD");  // a cut 4-byte character: 1
  EXPECT_EQ(utf8_lossy("ok \xf0\x9f\x94\x8d"), "ok 🔍");
  // Token 235 is the second half of " 🔍" (95069, 235): alone it is not UTF-8.
  const std::vector<int32_t> half = {235};
  EXPECT_EQ(test::qwen3_tokenizer().decode(half), "\xEF\xBF\xBD");
}

}  // namespace
}  // namespace loopvla
