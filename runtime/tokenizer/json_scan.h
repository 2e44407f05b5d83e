// A strict, allocation-light JSON reader for tokenizer.json. A general DOM parser (nlohmann) takes
// seconds on the 11 MB Qwen file, most of it spent building 300,000 small objects that the
// tokenizer copies out again; this reader walks the text once and hands strings and integers to
// the caller. Only the big sections (model.vocab, model.merges) are read with it; the small ones
// are cut out as raw text (skip_value) and parsed by nlohmann. Every error names the byte offset
// and the JSON path being read.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace loopvla::tokenizer {

class JsonScanner {
 public:
  // `origin` names the file in errors.
  JsonScanner(std::string_view text, std::string origin) : text_(text), origin_(std::move(origin)) {}

  // The JSON path shown in errors (e.g. "model.vocab"); the caller keeps it current.
  void set_context(std::string context) { context_ = std::move(context); }

  // Skips whitespace and returns the next byte without consuming it; throws at end of input.
  char peek();
  bool at_end();
  void expect(char c);
  // After a value inside an object/array: consumes ',' and returns true, or consumes `close` and
  // returns false.
  bool next_item(char close);
  // Starts an object or array: consumes `open`; returns false (and consumes `close`) when empty.
  bool begin(char open, char close);

  // A JSON string, escapes decoded into UTF-8 (\uXXXX surrogate pairs joined; a lone surrogate
  // is an error). Returns a view valid until the next call (into `scratch_` or the input).
  std::string_view read_string();
  int64_t read_integer();
  // Skips one value of any kind, checking its syntax; returns its raw text.
  std::string_view skip_value();

  size_t offset() const { return pos_; }
  [[noreturn]] void fail(const std::string& what) const;

 private:
  void skip_whitespace();
  void skip_literal(std::string_view word);
  void skip_number();
  uint32_t read_hex4();

  std::string_view text_;
  std::string origin_;
  std::string context_;
  size_t pos_ = 0;
  std::string scratch_;
};

}  // namespace loopvla::tokenizer
