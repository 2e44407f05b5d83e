// Loop-form and optimized model files: ONE safetensors file. Tensors are the graph's weights under
// their graph names (model.layers.N.*, heads.*, tokens.*), so any safetensors reader loads them;
// __metadata__ holds loopvla.format (version), loopvla.config (JSON) and loopvla.graph (IR text).
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "graph/ir.h"

namespace loopvla {

inline constexpr const char* kModelFormatVersion = "1";

void write_model_file(const std::string& path, const Graph& graph, const nlohmann::json& config);

}  // namespace loopvla
