// Loop-form and optimized model files: ONE safetensors file. Tensors are the graph's weights under
// their graph names (model.layers.N.*, heads.*, tokens.*), so any safetensors reader loads them;
// __metadata__ holds loopvla.format (version), loopvla.config (JSON) and loopvla.graph (IR text).
#pragma once

#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "graph/ir.h"

namespace loopvla {

inline constexpr const char* kModelFormatVersion = "1";

// Text files a model carries so that nothing of its source is needed afterwards (tokenizer.json,
// tokenizer_config.json, preprocessor_config.json): __metadata__ keys "loopvla.asset.<file name>".
using ModelAssets = std::map<std::string, std::string>;
inline constexpr const char* kAssetPrefix = "loopvla.asset.";

void write_model_file(const std::string& path, const Graph& graph, const nlohmann::json& config, const ModelAssets& assets = {});

class SafetensorsFile;

// The assets in a model file's metadata (none for files the toolchain did not write).
ModelAssets model_file_assets(const SafetensorsFile& file);
// The asset files of an HF model directory that are present (the names above).
ModelAssets hf_directory_assets(const std::string& dir);

}  // namespace loopvla
