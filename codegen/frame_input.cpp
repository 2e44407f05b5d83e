// The camera frames a generated runtime takes: checked against the tower the graph was converted for.
#include <string>

#include "codegen/codegen.h"
#include "runtime/error.h"

namespace loopvla::codegen {
namespace {

std::string grid_text(const std::vector<int64_t>& g, size_t i) {
  return std::to_string(g[i]) + "x" + std::to_string(g[i + 1]) + "x" + std::to_string(g[i + 2]);
}

}  // namespace

bool graph_has_input(const Graph& graph, const std::string& name) {
  for (ValueId id : graph.top()) {
    const Node& n = graph.node(id);
    if (n.kind == OpKind::kInput && attr_string(n, "name") == name) return true;
  }
  return false;
}

std::vector<int64_t> image_grids_of(const Graph& graph) {
  const auto it = graph.attrs().find("image_grids");
  if (it == graph.attrs().end()) return {};
  const auto* flat = std::get_if<std::vector<int64_t>>(&it->second);
  if (flat == nullptr || flat->empty() || flat->size() % 3 != 0) throw InputError("graph attribute 'image_grids' must be a list of (t, h, w) triples");
  return *flat;
}

void check_frame_input(const Graph& graph, const FrameInput& f) {
  const std::vector<int64_t> grids = image_grids_of(graph);
  if (grids.empty() || !graph_has_input(graph, "pixel_values")) {
    throw InputError("--image-size / --views: the model has no vision tower (convert it with --image-grid to deploy camera frames)");
  }
  const auto images = static_cast<int64_t>(grids.size() / 3);
  if (f.views != images) {
    throw InputError("--views " + std::to_string(f.views) + ": the model's vision tower was converted for " + std::to_string(images) + " image(s) (image_grids)");
  }
  if (f.height < 1 || f.width < 1) throw InputError("--image-size must be WIDTHxHEIGHT with both sides positive");
  validate_preprocessor_config(f.config);
  const ImageSize size = preprocessed_size(f.config, f.height, f.width);
  const int64_t p = f.config.patch_size;
  for (size_t i = 0; i < grids.size(); i += 3) {
    if (grids[i] != 1) throw InputError("image_grids " + grid_text(grids, i) + ": a camera frame is one image (t = 1)");
    if (size.height != grids[i + 1] * p || size.width != grids[i + 2] * p) {
      throw InputError("--image-size " + std::to_string(f.width) + "x" + std::to_string(f.height) + " is preprocessed to " + std::to_string(size.width) + "x" +
                       std::to_string(size.height) + " (grid 1x" + std::to_string(size.height / p) + "x" + std::to_string(size.width / p) +
                       ") but view " + std::to_string(i / 3) + "'s tower grid is " + grid_text(grids, i) + " (" + std::to_string(grids[i + 2] * p) + "x" +
                       std::to_string(grids[i + 1] * p) + " after preprocessing)");
    }
  }
  const int64_t values = 3 * f.config.temporal_patch_size * p * p;
  for (ValueId id : graph.top()) {
    const Node& n = graph.node(id);
    if (n.kind == OpKind::kInput && attr_string(n, "name") == "pixel_values" && n.type.dims[1] != values) {
      throw InputError("preprocessor_config.json: patch_size " + std::to_string(p) + " and temporal_patch_size " + std::to_string(f.config.temporal_patch_size) +
                       " give rows of " + std::to_string(values) + " values, the tower's patch embedding takes " + std::to_string(n.type.dims[1]));
    }
  }
}

}  // namespace loopvla::codegen
