// Building generated C++ text: indented lines, and identifiers made from IR names.
#pragma once

#include <cctype>
#include <sstream>
#include <string>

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

}  // namespace loopvla::codegen
