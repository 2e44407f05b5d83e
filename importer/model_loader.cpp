#include "importer/model_loader.h"

#include <filesystem>

#include "graph/text_format.h"
#include "graph/verifier.h"
#include "importer/decoder_graph.h"
#include "runtime/io/safetensors.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

Graph load_graph_file(const std::string& path) {
  auto file = std::make_shared<SafetensorsFile>(path);
  const auto it = file->metadata().find("loopvla.graph");
  if (it == file->metadata().end()) {
    throw InputError(path + ": not a loopvla model (no loopvla.graph in the metadata); pass an HF checkpoint directory instead");
  }
  Graph g;
  for (const TensorInfo& t : file->tensors()) g.add_weight(t.name, WeightRef{t.dtype, t.shape, file->data(t), &file->mapping()});
  try {
    parse_graph(it->second, g);
    verify_graph(g);
  } catch (const InputError& e) {
    throw InputError(path + ": " + e.what());
  }
  g.keep_alive(file);
  return g;
}

}  // namespace

Graph load_graph(const std::string& path, const LoadOptions& options) {
  if (std::filesystem::is_directory(path)) {
    auto checkpoint = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(path));
    Graph g = build_decoder_graph(checkpoint, DecoderGraphOptions{options.seq_bound, true, options.image_grids});
    verify_graph(g);
    return g;
  }
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such file or directory");
  return load_graph_file(path);
}

}  // namespace loopvla
