#include "importer/json_file.h"

#include <fstream>
#include <sstream>

#include "runtime/error.h"

namespace loopvla {

nlohmann::json read_json_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::stringstream text;
  text << in.rdbuf();
  return parse_json_text(text.str(), path);
}

nlohmann::json parse_json_text(const std::string& text, const std::string& label) {
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(label + ": not valid JSON: " + e.what());
  }
}

}  // namespace loopvla
