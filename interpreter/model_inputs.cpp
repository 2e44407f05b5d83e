#include "interpreter/model_inputs.h"

#include <algorithm>

#include "runtime/error.h"
#include "runtime/positions.h"

namespace loopvla {
namespace {

const Node* find_input(const Graph& g, const std::string& name) {
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kInput && attr_string(n, "name") == name) return &n;
  }
  return nullptr;
}

// A graph attribute from the model file, which may be anything: an integer or a named error.
int64_t graph_int_attr(const Graph& g, const std::string& key, int64_t fallback) {
  const auto it = g.attrs().find(key);
  if (it == g.attrs().end()) return fallback;
  const auto* value = std::get_if<int64_t>(&it->second);
  if (value == nullptr) throw InputError("graph attribute '" + key + "' must be an integer");
  return *value;
}

std::string grid_text(const std::vector<int64_t>& flat) {
  std::string text;
  for (size_t i = 0; i + 2 < flat.size(); i += 3) {
    text += (text.empty() ? "" : ", ") + std::to_string(flat[i]) + "x" + std::to_string(flat[i + 1]) + "x" + std::to_string(flat[i + 2]);
  }
  return "[" + text + "]";
}

// The image grids the graph's tower was built for: (t, h, w) triples, empty without a tower.
std::vector<int64_t> tower_grids(const Graph& g) {
  const auto it = g.attrs().find("image_grids");
  if (it == g.attrs().end()) return {};
  const auto* flat = std::get_if<std::vector<int64_t>>(&it->second);
  if (flat == nullptr || flat->size() % 3 != 0) throw InputError("graph attribute 'image_grids' must be a list of (t, h, w) triples");
  return *flat;
}

void check_image_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs) {
  const Node* pixels = find_input(graph, "pixel_values");
  if (pixels == nullptr) {
    if (inputs.count("pixel_values")) throw InputError("pixel_values given to a model without a vision tower");
    return;
  }
  const std::vector<int64_t> built = tower_grids(graph);
  std::vector<int64_t> given;
  for (const ImageGrid& g : image_grids_of(inputs)) given.insert(given.end(), {g.t, g.h, g.w});
  if (!inputs.count("image_grid_thw")) {
    inputs["image_grid_thw"] = HostTensor::ints({static_cast<int64_t>(built.size() / 3), 3}, built);
  } else if (given != built) {
    throw InputError("image_grid_thw " + grid_text(given) + " disagrees with the grids the model's vision tower was built for " + grid_text(built));
  }
  const auto it = inputs.find("pixel_values");
  if (it == inputs.end()) throw InputError("input 'pixel_values' is required: the model has a vision tower for images " + grid_text(built));
  const HostTensor& p = it->second;
  const int64_t rows = pixels->type.dims[0], width = pixels->type.dims[1];
  if (p.dtype != DType::kF32 || p.shape.size() != 2) throw InputError("input 'pixel_values' must be f32 [patches, " + std::to_string(width) + "]");
  if (p.shape[0] != rows) {
    throw InputError("pixel_values has " + std::to_string(p.shape[0]) + " rows but image_grid_thw " + grid_text(built) + " needs " + std::to_string(rows) + " (the sum of t*h*w)");
  }
  if (p.shape[1] != width) throw InputError("pixel_values rows hold " + std::to_string(p.shape[1]) + " values, the vision tower takes " + std::to_string(width) + " (C*T*P*P)");
}

}  // namespace

void complete_inputs(const Graph& graph, std::map<std::string, HostTensor>& inputs) {
  check_image_inputs(graph, inputs);
  const Node* positions = find_input(graph, "position_ids");
  if (positions == nullptr || inputs.count("position_ids")) return;
  const int64_t image_token = graph_int_attr(graph, "image_token_id", -1);
  const int64_t merge = std::max<int64_t>(1, graph_int_attr(graph, "spatial_merge_size", 2));
  HostTensor ids = position_ids_for(inputs, static_cast<int64_t>(positions->type.dims.size()), image_token, merge);
  inputs["position_ids"] = std::move(ids);
}

}  // namespace loopvla
