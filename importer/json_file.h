// Reading JSON files (config.json, index files) with errors that name the file.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace loopvla {

nlohmann::json read_json_file(const std::string& path);
// JSON text from a file's metadata or elsewhere; `label` names it in the error ("FILE: loopvla.config").
nlohmann::json parse_json_text(const std::string& text, const std::string& label);

}  // namespace loopvla
