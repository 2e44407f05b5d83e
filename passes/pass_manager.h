// The pass pipeline: an explicit, named, ordered list of passes. The verifier runs after every
// pass when asked (tests, debug); a pass's output can be printed; per-pass time is reported.
#pragma once

#include <functional>
#include <iosfwd>
#include <set>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla {

struct Pass {
  std::string name;
  std::function<void(Graph&)> run;
};

struct PassOptions {
  bool verify_each = true;
  std::set<std::string> print_after;  // pass names, or "all"
  bool time_passes = false;
  std::ostream* log = nullptr;        // where dumps and timings go (required for either)
};

class PassManager {
 public:
  PassManager& add(Pass pass);
  void run(Graph& graph, const PassOptions& options) const;
  const std::vector<Pass>& passes() const { return passes_; }

 private:
  std::vector<Pass> passes_;
};

// Every pass the toolchain knows, by name (for --passes LIST).
const std::vector<Pass>& registered_passes();
const Pass& find_pass(const std::string& name);  // throws InputError naming the known ones

}  // namespace loopvla
