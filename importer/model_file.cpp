#include "importer/model_file.h"

#include "graph/text_format.h"
#include "runtime/io/safetensors_writer.h"

namespace loopvla {

void write_model_file(const std::string& path, const Graph& graph, const nlohmann::json& config) {
  std::vector<TensorToWrite> tensors;
  for (const auto& [name, w] : graph.weights()) {
    if (w.produce) tensors.push_back(TensorToWrite{name, w.dtype, w.shape, w.produce});
    else if (w.file) tensors.push_back(tensor_from_file(name, w.dtype, w.shape, *w.file, w.bytes));
    else tensors.push_back(tensor_from_bytes(name, w.dtype, w.shape, w.bytes));
  }
  write_safetensors(path, std::move(tensors),
                    {{"format", "pt"},
                     {"loopvla.format", kModelFormatVersion},
                     {"loopvla.config", config.dump()},
                     {"loopvla.graph", print_graph(graph)}});
}

}  // namespace loopvla
