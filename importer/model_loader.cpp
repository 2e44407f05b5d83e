#include "importer/model_loader.h"

#include <filesystem>

#include "graph/text_format.h"
#include "graph/verifier.h"
#include "importer/decoder_graph.h"
#include "runtime/io/safetensors.h"
#include "runtime/error.h"
#include "runtime/positions.h"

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

const Node* find_input(const Graph& g, const std::string& name) {
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kInput && attr_string(n, "name") == name) return &n;
  }
  return nullptr;
}

}  // namespace

Graph load_graph(const std::string& path, const LoadOptions& options) {
  if (std::filesystem::is_directory(path)) {
    auto checkpoint = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(path));
    Graph g = build_decoder_graph(checkpoint, DecoderGraphOptions{options.seq_bound, true});
    verify_graph(g);
    return g;
  }
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such file or directory");
  return load_graph_file(path);
}

void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs) {
  const Node* positions = find_input(graph, "position_ids");
  if (positions == nullptr || inputs.count("position_ids")) return;
  const auto token_attr = graph.attrs().find("image_token_id");
  const int64_t image_token = token_attr == graph.attrs().end() ? -1 : std::get<int64_t>(token_attr->second);
  const auto merge_attr = graph.attrs().find("spatial_merge_size");
  const int64_t merge = merge_attr == graph.attrs().end() ? 2 : std::max<int64_t>(1, std::get<int64_t>(merge_attr->second));
  HostTensor ids = position_ids_for(inputs, static_cast<int64_t>(positions->type.dims.size()), image_token, merge);
  inputs["position_ids"] = std::move(ids);
}

}  // namespace loopvla
