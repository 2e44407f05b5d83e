#include "runtime/tokenizer/json_scan.h"

#include <vector>

#include "runtime/error.h"

namespace loopvla::tokenizer {
namespace {

// Nesting deeper than this is refused rather than risked (tokenizer.json nests about 5 deep).
constexpr size_t kMaxDepth = 256;

void append_utf8(std::string& out, uint32_t cp) {
  if (cp < 0x80) {
    out.push_back(static_cast<char>(cp));
  } else if (cp < 0x800) {
    out.push_back(static_cast<char>(0xc0 | (cp >> 6)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3f)));
  } else if (cp < 0x10000) {
    out.push_back(static_cast<char>(0xe0 | (cp >> 12)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3f)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3f)));
  } else {
    out.push_back(static_cast<char>(0xf0 | (cp >> 18)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3f)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3f)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3f)));
  }
}

}  // namespace

void JsonScanner::fail(const std::string& what) const {
  std::string where = origin_ + ": " + what + " at byte " + std::to_string(pos_);
  if (!context_.empty()) where += " (in " + context_ + ")";
  throw InputError(where);
}

void JsonScanner::skip_whitespace() {
  while (pos_ < text_.size()) {
    const char c = text_[pos_];
    if (c != ' ' && c != '\n' && c != '\r' && c != '\t') return;
    ++pos_;
  }
}

bool JsonScanner::at_end() {
  skip_whitespace();
  return pos_ >= text_.size();
}

char JsonScanner::peek() {
  skip_whitespace();
  if (pos_ >= text_.size()) fail("truncated JSON: unexpected end of file");
  return text_[pos_];
}

void JsonScanner::expect(char c) {
  if (peek() != c) fail(std::string("expected '") + c + "', found '" + text_[pos_] + "'");
  ++pos_;
}

bool JsonScanner::begin(char open, char close) {
  expect(open);
  if (peek() == close) {
    ++pos_;
    return false;
  }
  return true;
}

bool JsonScanner::next_item(char close) {
  const char c = peek();
  ++pos_;
  if (c == ',') return true;
  if (c == close) return false;
  --pos_;
  fail(std::string("expected ',' or '") + close + "'");
}

uint32_t JsonScanner::read_hex4() {
  if (pos_ + 4 > text_.size()) fail("truncated JSON: unexpected end of file in a \\u escape");
  uint32_t v = 0;
  for (int k = 0; k < 4; ++k) {
    const char c = text_[pos_++];
    v <<= 4;
    if (c >= '0' && c <= '9') v |= static_cast<uint32_t>(c - '0');
    else if (c >= 'a' && c <= 'f') v |= static_cast<uint32_t>(c - 'a' + 10);
    else if (c >= 'A' && c <= 'F') v |= static_cast<uint32_t>(c - 'A' + 10);
    else fail("bad hex digit in a \\u escape");
  }
  return v;
}

std::string_view JsonScanner::read_string() {
  expect('"');
  const size_t start = pos_;
  // Fast path: no escapes, the view points into the input.
  while (pos_ < text_.size()) {
    const char c = text_[pos_];
    if (c == '"') return text_.substr(start, pos_++ - start);
    if (c == '\\') break;
    if (static_cast<unsigned char>(c) < 0x20) fail("control character inside a string");
    ++pos_;
  }
  scratch_.assign(text_.substr(start, pos_ - start));
  while (true) {
    if (pos_ >= text_.size()) fail("truncated JSON: unexpected end of file inside a string");
    const char c = text_[pos_++];
    if (c == '"') return scratch_;
    if (static_cast<unsigned char>(c) < 0x20) {
      --pos_;
      fail("control character inside a string");
    }
    if (c != '\\') {
      scratch_.push_back(c);
      continue;
    }
    if (pos_ >= text_.size()) fail("truncated JSON: unexpected end of file inside a string");
    const char e = text_[pos_++];
    switch (e) {
      case '"': scratch_.push_back('"'); break;
      case '\\': scratch_.push_back('\\'); break;
      case '/': scratch_.push_back('/'); break;
      case 'b': scratch_.push_back('\b'); break;
      case 'f': scratch_.push_back('\f'); break;
      case 'n': scratch_.push_back('\n'); break;
      case 'r': scratch_.push_back('\r'); break;
      case 't': scratch_.push_back('\t'); break;
      case 'u': {
        uint32_t cp = read_hex4();
        if (cp >= 0xdc00 && cp <= 0xdfff) fail("lone low surrogate in a \\u escape");
        if (cp >= 0xd800 && cp <= 0xdbff) {
          if (pos_ + 2 > text_.size() || text_[pos_] != '\\' || text_[pos_ + 1] != 'u') {
            fail("high surrogate not followed by a low surrogate");
          }
          pos_ += 2;
          const uint32_t low = read_hex4();
          if (low < 0xdc00 || low > 0xdfff) fail("high surrogate not followed by a low surrogate");
          cp = 0x10000 + ((cp - 0xd800) << 10) + (low - 0xdc00);
        }
        append_utf8(scratch_, cp);
        break;
      }
      default:
        --pos_;
        fail("bad escape in a string");
    }
  }
}

int64_t JsonScanner::read_integer() {
  const char first = peek();
  const size_t start = pos_;
  const bool negative = first == '-';
  if (negative) ++pos_;
  if (pos_ >= text_.size() || text_[pos_] < '0' || text_[pos_] > '9') fail("expected an integer");
  int64_t v = 0;
  while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') {
    if (v > (INT64_MAX - 9) / 10) fail("integer out of range");
    v = v * 10 + (text_[pos_++] - '0');
  }
  if (pos_ < text_.size() && (text_[pos_] == '.' || text_[pos_] == 'e' || text_[pos_] == 'E')) {
    pos_ = start;
    fail("expected an integer, found a fraction or exponent");
  }
  return negative ? -v : v;
}

void JsonScanner::skip_literal(std::string_view word) {
  if (text_.substr(pos_, word.size()) != word) fail("bad literal (expected " + std::string(word) + ")");
  pos_ += word.size();
}

void JsonScanner::skip_number() {
  auto digits = [&] {
    const size_t from = pos_;
    while (pos_ < text_.size() && text_[pos_] >= '0' && text_[pos_] <= '9') ++pos_;
    if (pos_ == from) fail("bad number");
  };
  if (text_[pos_] == '-') ++pos_;
  digits();
  if (pos_ < text_.size() && text_[pos_] == '.') {
    ++pos_;
    digits();
  }
  if (pos_ < text_.size() && (text_[pos_] == 'e' || text_[pos_] == 'E')) {
    ++pos_;
    if (pos_ < text_.size() && (text_[pos_] == '+' || text_[pos_] == '-')) ++pos_;
    digits();
  }
}

std::string_view JsonScanner::skip_value() {
  peek();
  const size_t start = pos_;
  // Containers still open, innermost last: iterative, so deep nesting cannot overflow the stack.
  std::vector<char> open;
  bool expect_value = true;
  while (true) {
    if (expect_value) {
      const char c = peek();
      if (c == '{' || c == '[') {
        if (open.size() >= kMaxDepth) fail("JSON nested too deeply");
        ++pos_;
        open.push_back(c == '{' ? '}' : ']');
        if (peek() == open.back()) {
          ++pos_;
          open.pop_back();
          expect_value = false;
        } else if (c == '{') {
          read_string();
          expect(':');
        }
      } else {
        if (c == '"') read_string();
        else if (c == 't') skip_literal("true");
        else if (c == 'f') skip_literal("false");
        else if (c == 'n') skip_literal("null");
        else if (c == '-' || (c >= '0' && c <= '9')) skip_number();
        else fail(std::string("unexpected character '") + c + "'");
        expect_value = false;
      }
      if (expect_value) continue;
    }
    if (open.empty()) return text_.substr(start, pos_ - start);
    const char close = open.back();
    if (next_item(close)) {
      if (close == '}') {
        read_string();
        expect(':');
      }
      expect_value = true;
    } else {
      open.pop_back();
    }
  }
}

}  // namespace loopvla::tokenizer
