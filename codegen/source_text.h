// Building generated C++ text: indented lines, and identifiers made from IR names.
#pragma once

#include <cctype>
#include <charconv>
#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace loopvla::codegen {

struct Code {
  std::ostringstream text;
  int indent = 0;

  void line(const std::string& s) { text << std::string(static_cast<size_t>(2 * indent), ' ') << s << "\n"; }
  void blank() { text << "\n"; }
};

// "layers.0.attn.q" -> "layers_0_attn_q": every other character becomes '_', and a leading digit
// gets a 'v' in front.
inline std::string identifier(const std::string& name) {
  std::string id;
  for (char ch : name) id += std::isalnum(static_cast<unsigned char>(ch)) ? ch : '_';
  if (id.empty() || std::isdigit(static_cast<unsigned char>(id[0]))) id = "v" + id;
  return id;
}

// "place.action_positions.ids" -> "PlaceActionPositionsIds".
inline std::string camel(const std::string& name) {
  std::string out;
  bool upper = true;
  for (char ch : name) {
    if (!std::isalnum(static_cast<unsigned char>(ch))) {
      upper = true;
      continue;
    }
    out += upper ? static_cast<char>(std::toupper(static_cast<unsigned char>(ch))) : ch;
    upper = false;
  }
  return out;
}

// Numbers in generated sources (checked in as golden files) print in the shortest form that
// parses back to the same bits (std::to_chars), independent of the C library's locale, and
// always as floating-point literals ("1.0", "1e-06").
template <typename T>
std::string shortest_literal(T v) {
  char buf[64];
  const auto [end, error] = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, end);
  if (error != std::errc() || s.find_first_of("ni") != std::string::npos) throw std::invalid_argument("codegen: " + s + " has no C++ literal");
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}
inline std::string double_literal(double v) { return shortest_literal(v); }
inline std::string float_literal(float v) { return shortest_literal(v) + "f"; }

inline std::string int_list(const std::vector<int64_t>& values) {
  std::string s;
  for (size_t i = 0; i < values.size(); ++i) s += (i ? ", " : "") + std::to_string(values[i]);
  return s;
}

}  // namespace loopvla::codegen
