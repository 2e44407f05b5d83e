// One side of a verification: a model the interpreter runs (an HF directory or a model file
// loopvla wrote) or a generated runtime directory whose built `policy` program is run.
#pragma once

#include <map>
#include <optional>
#include <string>

#include "graph/ir.h"
#include "interpreter/interpreter.h"
#include "runtime/positions.h"
#include "runtime/preprocess/image_preprocess.h"

namespace loopvla {

class Stage {
 public:
  // Throws InputError when `path` is neither a loadable model nor a built generated runtime. An HF
  // directory's vision tower is built for `image_grids` (the inputs' image_grid_thw).
  explicit Stage(const std::string& path, const std::vector<ImageGrid>& image_grids = {});

  // The graph, for models; none for generated runtimes (they carry no IR).
  const Graph* graph() const { return graph_ ? &*graph_ : nullptr; }
  bool is_runtime() const { return !program_.empty(); }

  // Runs one step. Inputs are completed the way each side completes them (position ids). A
  // runtime has no marked values: with mark_all its outputs are the plain outputs. Camera
  // `frames` in the inputs go to a runtime as they are and to a model through `preprocessor`
  // (InputError when it is null).
  Interpreter::Traced run(std::map<std::string, HostTensor> inputs, const RunOptions& options, const PreprocessorConfig* preprocessor = nullptr) const;

 private:
  std::string path_;
  std::optional<Graph> graph_;
  std::string program_;  // DIR/build/policy
};

}  // namespace loopvla
