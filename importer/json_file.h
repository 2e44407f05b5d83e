// Reading JSON files (config.json, index files) with errors that name the file.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace loopvla {

nlohmann::json read_json_file(const std::string& path);

}  // namespace loopvla
