// Memory planning: every value an execution materializes gets an offset in one arena, assigned by
// liveness, so values whose lifetimes do not overlap share bytes. Loop bodies are planned once and
// reused by every iteration; values from outside a loop that its body reads stay live across the
// whole loop; per-iteration stacks are sized for the loop's bound. The plan is verified by
// checking every pair of simultaneously live values for overlap.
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

MemoryPlan plan_memory(const Graph& graph, int64_t seq_len);

// Throws std::logic_error naming two overlapping live buffers.
void check_memory_plan(const MemoryPlan& plan);

// Records the plan in the IR: each planned node gets arena_offset, the graph arena_bytes and
// arena_seq_len.
void annotate_memory_plan(Graph& graph, const MemoryPlan& plan);

std::string describe_memory_plan(const MemoryPlan& plan);

}  // namespace loopvla
