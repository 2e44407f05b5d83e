// Memory planning: every value an execution materializes gets an offset in one arena, assigned by
// liveness, so values whose lifetimes do not overlap share bytes. Loop bodies are planned once and
// reused by every iteration; values from outside a loop that its body reads stay live across the
// whole loop; per-iteration stacks are sized for the loop's bound. Views (is_view) get no buffer:
// they read their base's bytes, which stay live as long as the view is used. The plan is verified
// by checking every pair of simultaneously live values for overlap.
//
// The plan depends on the sequence-length bound, which is a deployment choice: codegen makes it at
// --max-seq-len, the one place that allocates by it (the interpreter allocates per value), and
// `optimize` only reports the arena a plan at --plan-seq-len takes. Offsets are not written into
// the IR: they would hold for one bound only, and a reader of a model file would have to check
// them against the graph's liveness, which is recomputing the plan.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla {

struct PlannedBuffer {
  ValueId value = kNoValue;
  std::string name;
  int64_t bytes = 0;
  int64_t offset = 0;
  int64_t first = 0, last = 0;  // live interval in planning positions
};

struct MemoryPlan {
  int64_t seq_len = 0;
  int64_t arena_bytes = 0;  // peak
  int64_t naive_bytes = 0;  // every buffer separately
  std::vector<PlannedBuffer> buffers;
};

inline constexpr int64_t kArenaAlignment = 64;

// Ops whose result is a contiguous window of their first operand's bytes (reshape: all of them;
// slice_rows: rows start..; select_row: one row picked at run time), so generated code points into
// the operand instead of copying.
bool is_view(const Node& node);

MemoryPlan plan_memory(const Graph& graph, int64_t seq_len);

// Throws std::logic_error naming two overlapping live buffers.
void check_memory_plan(const MemoryPlan& plan);

std::string describe_memory_plan(const MemoryPlan& plan);

}  // namespace loopvla
