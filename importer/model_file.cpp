#include "importer/model_file.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "graph/text_format.h"
#include "runtime/error.h"
#include "runtime/io/safetensors.h"
#include "runtime/io/safetensors_writer.h"

namespace loopvla {

void write_model_file(const std::string& path, const Graph& graph, const nlohmann::json& config, const ModelAssets& assets) {
  std::vector<TensorToWrite> tensors;
  for (const auto& [name, w] : graph.weights()) {
    if (w.produce) tensors.push_back(TensorToWrite{name, w.dtype, w.shape, w.produce});
    else if (w.file) tensors.push_back(tensor_from_file(name, w.dtype, w.shape, *w.file, w.bytes));
    else tensors.push_back(tensor_from_bytes(name, w.dtype, w.shape, w.bytes));
  }
  std::map<std::string, std::string> metadata = {{"format", "pt"},
                                                  {"loopvla.format", kModelFormatVersion},
                                                  {"loopvla.config", config.dump()},
                                                  {"loopvla.graph", print_graph(graph)}};
  for (const auto& [name, text] : assets) metadata[kAssetPrefix + name] = text;
  write_safetensors(path, std::move(tensors), metadata);
}

ModelAssets model_file_assets(const SafetensorsFile& file) {
  ModelAssets assets;
  for (const auto& [key, value] : file.metadata()) {
    if (key.rfind(kAssetPrefix, 0) == 0) assets[key.substr(std::string(kAssetPrefix).size())] = value;
  }
  return assets;
}

ModelAssets hf_directory_assets(const std::string& dir) {
  ModelAssets assets;
  for (const char* name : {"tokenizer.json", "tokenizer_config.json", "preprocessor_config.json"}) {
    const std::filesystem::path file = std::filesystem::path(dir) / name;
    if (!std::filesystem::is_regular_file(file)) continue;
    std::ifstream in(file, std::ios::binary);
    std::ostringstream text;
    text << in.rdbuf();
    if (!in && !in.eof()) throw InputError(file.string() + ": cannot be read");
    assets[name] = text.str();
  }
  return assets;
}

}  // namespace loopvla
