#include "passes/pass_manager.h"

#include <chrono>
#include <ostream>

#include "graph/text_format.h"
#include "graph/verifier.h"
#include "passes/passes.h"
#include "runtime/error.h"

namespace loopvla {

PassManager& PassManager::add(Pass pass) {
  passes_.push_back(std::move(pass));
  return *this;
}

void PassManager::run(Graph& graph, const PassOptions& options) const {
  for (const Pass& pass : passes_) {
    const auto start = std::chrono::steady_clock::now();
    pass.run(graph);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    if (options.verify_each) {
      try {
        verify_graph(graph);
      } catch (const InputError& e) {
        throw std::logic_error("pass '" + pass.name + "' broke the graph: " + e.what());
      }
    }
    if (options.log && (options.print_after.count(pass.name) || options.print_after.count("all"))) {
      *options.log << "// ----- after " << pass.name << " -----\n" << print_graph(graph);
    }
    if (options.log && options.time_passes) *options.log << "// pass " << pass.name << ": " << ms << " ms\n";
  }
}

const std::vector<Pass>& registered_passes() {
  static const std::vector<Pass> passes = {
      {"dce", eliminate_dead_code},
      {"fuse_qkv", fuse_qkv},
      {"fuse_gate_up", fuse_gate_up},
      {"fuse_add_rms_norm", fuse_add_rms_norm},
      {"fold_norm_gamma", fold_norm_gamma},
      {"cse", eliminate_common_subexpressions},
      {"fold_constants", fold_constants},
  };
  return passes;
}

const Pass& find_pass(const std::string& name) {
  for (const Pass& p : registered_passes()) {
    if (p.name == name) return p;
  }
  std::string known;
  for (const Pass& p : registered_passes()) known += (known.empty() ? "" : ", ") + p.name;
  throw InputError("unknown pass '" + name + "' (known: " + known + ")");
}

}  // namespace loopvla
