#include <cmath>
#include <map>

#include "graph/text_format.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

enum class Tok { kIdent, kValue, kInt, kFloat, kString, kPunct, kEnd };

struct Token {
  Tok kind = Tok::kEnd;
  std::string text;
  int line = 0;
};

class Lexer {
 public:
  explicit Lexer(const std::string& text) : s_(text) {}

  std::vector<Token> run() {
    std::vector<Token> tokens;
    while (true) {
      skip_space();
      if (i_ >= s_.size()) break;
      tokens.push_back(next());
    }
    tokens.push_back({Tok::kEnd, "", line_});
    return tokens;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const { throw InputError("graph text line " + std::to_string(line_) + ": " + what); }

  void skip_space() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) {
      if (s_[i_] == '\n') ++line_;
      ++i_;
    }
  }

  static bool ident_char(char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.'; }

  Token next() {
    const char c = s_[i_];
    if (c == '"') return string_token();
    if (c == '%') {
      const size_t start = ++i_;
      while (i_ < s_.size() && std::isdigit(static_cast<unsigned char>(s_[i_]))) ++i_;
      if (i_ == start) fail("'%' must be followed by a number");
      return {Tok::kValue, s_.substr(start, i_ - start), line_};
    }
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '-') return number_token();
    if (std::isalpha(static_cast<unsigned char>(c)) || c == '_') {
      const size_t start = i_;
      while (i_ < s_.size() && ident_char(s_[i_])) ++i_;
      std::string word = s_.substr(start, i_ - start);
      if (word == "inf" || word == "nan") return {Tok::kFloat, word, line_};
      return {Tok::kIdent, word, line_};
    }
    if (std::string("(){}[],:=@^").find(c) != std::string::npos) {
      ++i_;
      return {Tok::kPunct, std::string(1, c), line_};
    }
    fail(std::string("unexpected character '") + c + "'");
  }

  Token string_token() {
    std::string out;
    ++i_;
    while (true) {
      if (i_ >= s_.size()) fail("unterminated string");
      const char c = s_[i_++];
      if (c == '"') break;
      if (c == '\n') fail("newline inside a string");
      if (c == '\\') {
        if (i_ >= s_.size()) fail("unterminated string");
        const char e = s_[i_++];
        out += e == 'n' ? '\n' : e;
        continue;
      }
      out += c;
    }
    return {Tok::kString, out, line_};
  }

  Token number_token() {
    const size_t start = i_;
    if (s_[i_] == '-') ++i_;
    if (s_.compare(i_, 3, "inf") == 0) {
      i_ += 3;
      return {Tok::kFloat, s_.substr(start, i_ - start), line_};
    }
    bool is_float = false;
    while (i_ < s_.size()) {
      const char c = s_[i_];
      if (std::isdigit(static_cast<unsigned char>(c))) { ++i_; continue; }
      if (c == '.' || c == 'e' || c == 'E' || ((c == '+' || c == '-') && (s_[i_ - 1] == 'e' || s_[i_ - 1] == 'E'))) {
        is_float = true;
        ++i_;
        continue;
      }
      break;
    }
    if (i_ == start || (i_ == start + 1 && s_[start] == '-')) fail("malformed number");
    return {is_float ? Tok::kFloat : Tok::kInt, s_.substr(start, i_ - start), line_};
  }

  const std::string& s_;
  size_t i_ = 0;
  int line_ = 1;
};

class Parser {
 public:
  Parser(const std::string& text, Graph& g) : tokens_(Lexer(text).run()), g_(g) {}

  void run() {
    expect_ident("loopvla.graph");
    if (parse_int() != 1) fail("unsupported graph text version");
    while (peek().kind != Tok::kEnd) top_statement();
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw InputError("graph text line " + std::to_string(peek().line) + ": " + what + " (at '" + peek().text + "')");
  }
  const Token& peek() const { return tokens_[pos_]; }
  Token take() { return tokens_[pos_ < tokens_.size() - 1 ? pos_++ : pos_]; }
  bool at_punct(const char* p) const { return peek().kind == Tok::kPunct && peek().text == p; }
  void expect_punct(const char* p) {
    if (!at_punct(p)) fail(std::string("expected '") + p + "'");
    take();
  }
  void expect_ident(const char* word) {
    if (peek().kind != Tok::kIdent || peek().text != word) fail(std::string("expected '") + word + "'");
    take();
  }
  int64_t parse_int() {
    if (peek().kind != Tok::kInt) fail("expected an integer");
    try {
      return std::stoll(take().text);
    } catch (const std::exception&) {
      fail("integer out of range");
    }
  }
  double parse_float_token() {
    const Token t = take();
    if (t.text == "nan") return NAN;
    if (t.text == "inf") return INFINITY;
    if (t.text == "-inf") return -INFINITY;
    try {
      return std::stod(t.text);
    } catch (const std::exception&) {
      fail("number out of range");
    }
  }
  std::string parse_string() {
    if (peek().kind != Tok::kString) fail("expected a string");
    return take().text;
  }

  void top_statement() {
    if (peek().kind == Tok::kIdent && peek().text == "seq_bound") {
      take();
      expect_punct("=");
      g_.set_seq_bound(parse_int());
    } else if (peek().kind == Tok::kIdent && peek().text == "graph_attr") {
      take();
      if (peek().kind != Tok::kIdent) fail("expected an attribute name");
      const std::string key = take().text;
      expect_punct("=");
      g_.attrs()[key] = parse_attr_value();
    } else if (peek().kind == Tok::kIdent && peek().text == "output") {
      take();
      const std::string name = parse_string();
      expect_punct("=");
      g_.outputs().emplace_back(name, use_value());
    } else {
      g_.top().push_back(node_statement());
    }
  }

  ValueId use_value() {
    if (peek().kind != Tok::kValue) fail("expected a value (%N)");
    const std::string name = take().text;
    const auto it = values_.find(name);
    if (it == values_.end()) fail("%" + name + " is not defined");
    return it->second;
  }

  void define_value(const std::string& name, ValueId id) {
    if (!values_.emplace(name, id).second) fail("%" + name + " defined twice");
  }

  Type parse_type() {
    if (peek().kind != Tok::kIdent) fail("expected a type");
    std::string dtype = take().text;
    for (char& c : dtype) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
    const auto parsed = parse_dtype(dtype);
    if (!parsed) fail("unknown dtype '" + dtype + "'");
    Type t{*parsed, {}};
    expect_punct("[");
    while (!at_punct("]")) {
      if (!t.dims.empty()) expect_punct(",");
      if (peek().kind == Tok::kIdent && peek().text == "S") {
        take();
        t.dims.push_back(kSeqDim);
      } else {
        const int64_t d = parse_int();
        if (d < 1 || d > (int64_t{1} << 40)) fail("dimension " + std::to_string(d) + " is outside 1..2^40");
        t.dims.push_back(d);
      }
    }
    expect_punct("]");
    return t;
  }

  AttrValue parse_attr_value() {
    if (peek().kind == Tok::kInt) return parse_int();
    if (peek().kind == Tok::kFloat) return parse_float_token();
    if (peek().kind == Tok::kString) return parse_string();
    const bool floats = peek().kind == Tok::kIdent && peek().text == "f";
    if (floats) take();
    if (!at_punct("[")) fail("expected an attribute value");
    take();
    std::vector<int64_t> ints;
    std::vector<double> doubles;
    while (!at_punct("]")) {
      if (!ints.empty() || !doubles.empty()) expect_punct(",");
      if (floats) doubles.push_back(peek().kind == Tok::kInt ? static_cast<double>(parse_int()) : parse_float_token());
      else ints.push_back(parse_int());
    }
    take();
    if (floats) return doubles;
    return ints;
  }

  ValueId node_statement() {
    if (peek().kind == Tok::kIdent && peek().text == "yield") {
      take();
      Node y;
      y.kind = OpKind::kYield;
      y.type = {DType::kBool, {}};
      y.operands = parse_operands();
      return g_.add_node(std::move(y));
    }
    if (peek().kind != Tok::kValue) fail("expected a statement");
    const std::string result = take().text;
    expect_punct("=");
    Node n;
    if (peek().kind != Tok::kIdent) fail("expected an op name");
    const std::string op = take().text;
    if (op == "weight") {
      n.kind = OpKind::kWeight;
      expect_punct("@");
      if (peek().kind != Tok::kIdent && peek().kind != Tok::kString) fail("expected a weight name");
      n.attrs["name"] = take().text;
    } else {
      const auto kind = parse_op_kind(op);
      if (!kind || *kind == OpKind::kBlockArg || *kind == OpKind::kYield) fail("unknown op '" + op + "'");
      n.kind = *kind;
      n.operands = parse_operands();
      if (at_punct("{")) n.attrs = parse_attrs();
    }
    expect_punct(":");
    n.type = parse_type();
    if (peek().kind == Tok::kString) n.name = take().text;
    const bool has_region = at_punct("{");
    if (has_region && n.kind != OpKind::kLoop) fail("only loops have a body");
    const ValueId id = g_.add_node(std::move(n));
    define_value(result, id);
    if (has_region) parse_region(id);
    return id;
  }

  std::vector<ValueId> parse_operands() {
    std::vector<ValueId> operands;
    expect_punct("(");
    while (!at_punct(")")) {
      if (!operands.empty()) expect_punct(",");
      operands.push_back(use_value());
    }
    take();
    return operands;
  }

  Attributes parse_attrs() {
    Attributes attrs;
    expect_punct("{");
    while (!at_punct("}")) {
      if (!attrs.empty()) expect_punct(",");
      if (peek().kind != Tok::kIdent) fail("expected an attribute name");
      const std::string key = take().text;
      expect_punct("=");
      if (!attrs.emplace(key, parse_attr_value()).second) fail("attribute '" + key + "' given twice");
    }
    take();
    return attrs;
  }

  // Region values stay visible after the region in this table; the verifier rejects such uses.
  void parse_region(ValueId loop) {
    auto region = std::make_unique<Region>();
    expect_punct("{");
    expect_punct("^");
    expect_punct("(");
    while (!at_punct(")")) {
      if (!region->args.empty()) expect_punct(",");
      if (peek().kind != Tok::kValue) fail("expected a region argument");
      const std::string name = take().text;
      expect_punct(":");
      Node arg;
      arg.kind = OpKind::kBlockArg;
      arg.type = parse_type();
      const ValueId id = g_.add_node(std::move(arg));
      define_value(name, id);
      region->args.push_back(id);
    }
    take();
    while (!at_punct("}")) {
      if (peek().kind == Tok::kEnd) fail("unterminated loop body");
      region->nodes.push_back(node_statement());
    }
    take();
    g_.node(loop).region = std::move(region);
  }

  std::vector<Token> tokens_;
  size_t pos_ = 0;
  Graph& g_;
  std::map<std::string, ValueId> values_;
};

}  // namespace

void parse_graph(const std::string& text, Graph& graph) { Parser(text, graph).run(); }

}  // namespace loopvla
