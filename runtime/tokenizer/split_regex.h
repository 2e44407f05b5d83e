// The Split pre-tokenizer: cuts text into pieces at the matches of a regex (behaviour Isolated:
// every match is a piece, and so is every gap between matches). tokenizer.json's patterns are
// Oniguruma regexes; PCRE2 (UTF + UCP mode) runs them with the same ordered-alternation
// backtracking and the same \p{L} / \p{N} / Unicode case folding. One difference is translated:
// Oniguruma's \s is the Unicode White_Space property, PCRE2 10.42's also takes U+180E (Mongolian
// vowel separator, a format character since Unicode 6.3), so \s and \S are rewritten as classes
// of White_Space = \p{Z} + U+0009-U+000D + U+0085 before compiling.
#pragma once

#include <memory>
#include <string>
#include <string_view>
#include <vector>

namespace loopvla::tokenizer {

class SplitRegex {
 public:
  // Throws InputError naming `origin` when the pattern does not compile.
  SplitRegex(std::string_view oniguruma_pattern, const std::string& origin);
  ~SplitRegex();
  SplitRegex(SplitRegex&&) noexcept;
  SplitRegex& operator=(SplitRegex&&) noexcept;

  // Appends the pieces of `text` (valid UTF-8) to `pieces`, in order; together they are `text`.
  void split(std::string_view text, std::vector<std::string_view>& pieces) const;

  // The pattern as PCRE2 compiles it (after the \s rewrite).
  const std::string& pcre2_pattern() const { return pattern_; }

 private:
  struct Compiled;
  std::string pattern_;
  std::unique_ptr<Compiled> compiled_;
};

// Oniguruma's \s and \S spelled as PCRE2 classes (exposed for the tests).
std::string translate_oniguruma_pattern(std::string_view pattern, const std::string& origin);

}  // namespace loopvla::tokenizer
