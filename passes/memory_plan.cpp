#include "passes/memory_plan.h"

#include <algorithm>
#include <map>
#include <sstream>
#include <stdexcept>

namespace loopvla {
namespace {

bool materialized(const Node& n) {
  switch (n.kind) {
    case OpKind::kInput: case OpKind::kWeight: case OpKind::kYield: case OpKind::kLoop:
    case OpKind::kDequantize:  // a constant of the weights, folded at load
      return false;
    default:
      return true;
  }
}

}  // namespace

bool is_view(const Node& n) { return n.kind == OpKind::kReshape || n.kind == OpKind::kSliceRows || n.kind == OpKind::kSelectRow; }

namespace {

int64_t buffer_bytes(const Type& t, int64_t seq) {
  int64_t n = static_cast<int64_t>(dtype_size(t.dtype));
  for (int64_t d : t.dims) n *= d == kSeqDim ? seq : d;
  return (n + kArenaAlignment - 1) / kArenaAlignment * kArenaAlignment;
}

class Planner {
 public:
  Planner(const Graph& g, int64_t seq) : g_(g), seq_(seq) {}

  MemoryPlan run() {
    number(g_.top());
    for (const auto& [name, id] : g_.outputs()) extend(id, position_);  // outputs live to the end
    MemoryPlan plan;
    plan.seq_len = seq_;
    for (const auto& [id, interval] : live_) {
      const Node& n = g_.node(id);
      plan.buffers.push_back({id, n.name, buffer_bytes(n.type, seq_), 0, interval.first, interval.second});
      plan.naive_bytes += plan.buffers.back().bytes;
    }
    assign_offsets(plan);
    return plan;
  }

 private:
  // Positions in execution order; a loop body's positions sit between the loop's start and end.
  void number(const std::vector<ValueId>& block) {
    for (ValueId id : block) {
      const Node& n = g_.node(id);
      const int64_t at = position_++;
      if (n.region) {
        for (ValueId arg : n.region->args) define(arg, at);
        for (ValueId op : n.operands) extend(op, at);
        number(n.region->nodes);
        const int64_t end = position_++;
        for (ValueId arg : n.region->args) extend(arg, end);
        // Outer values read inside the body must survive every iteration.
        for (ValueId inner : n.region->nodes) {
          for (ValueId op : g_.node(inner).operands) {
            const ValueId held = storage(op);
            if (live_.count(held) && live_[held].first < at) extend(held, end);
          }
        }
        loop_start_[id] = at;
        loop_end_[id] = end;
        continue;
      }
      if (n.kind == OpKind::kLoopResult) {  // written by the loop while it runs
        define(id, loop_start_[n.operands[0]]);
        continue;
      }
      if (n.kind == OpKind::kFusedNorm) {  // written by its add_rms_norm
        define(id, live_.at(n.operands[0]).first);
        continue;
      }
      for (ValueId op : n.operands) extend(op, g_.node(op).kind == OpKind::kLoop ? loop_end_[op] : at);
      if (is_view(n)) {
        storage_[id] = storage(n.operands[0]);
        continue;
      }
      if (materialized(n)) define(id, at);
    }
  }

  // The value whose buffer holds `id`: itself, or for a view the value it is a window of.
  ValueId storage(ValueId id) const {
    const auto it = storage_.find(id);
    return it == storage_.end() ? id : it->second;
  }
  void define(ValueId id, int64_t at) { live_[id] = {at, at}; }
  // A use of `id` at `at` keeps the buffer that holds it live (a view's base, for a view).
  void extend(ValueId id, int64_t at) {
    const auto it = live_.find(storage(id));
    if (it != live_.end()) it->second.second = std::max(it->second.second, at);
  }

  // Largest buffers first, each at the lowest offset clear of every placed buffer it overlaps in time.
  static void assign_offsets(MemoryPlan& plan) {
    std::vector<size_t> order(plan.buffers.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return plan.buffers[a].bytes > plan.buffers[b].bytes; });
    std::vector<size_t> placed;
    for (size_t i : order) {
      PlannedBuffer& b = plan.buffers[i];
      std::vector<std::pair<int64_t, int64_t>> taken;
      for (size_t j : placed) {
        const PlannedBuffer& o = plan.buffers[j];
        if (o.first <= b.last && b.first <= o.last) taken.emplace_back(o.offset, o.offset + o.bytes);
      }
      std::sort(taken.begin(), taken.end());
      int64_t offset = 0;
      for (const auto& [lo, hi] : taken) {
        if (offset + b.bytes <= lo) break;
        offset = std::max(offset, hi);
      }
      b.offset = offset;
      plan.arena_bytes = std::max(plan.arena_bytes, offset + b.bytes);
      placed.push_back(i);
    }
  }

  const Graph& g_;
  int64_t seq_;
  int64_t position_ = 0;
  std::map<ValueId, std::pair<int64_t, int64_t>> live_;
  std::map<ValueId, int64_t> loop_start_, loop_end_;
  std::map<ValueId, ValueId> storage_;  // view -> the value whose buffer it reads
};

}  // namespace

MemoryPlan plan_memory(const Graph& graph, int64_t seq_len) {
  MemoryPlan plan = Planner(graph, seq_len).run();
  check_memory_plan(plan);
  return plan;
}

void check_memory_plan(const MemoryPlan& plan) {
  for (size_t i = 0; i < plan.buffers.size(); ++i) {
    const PlannedBuffer& a = plan.buffers[i];
    if (a.offset < 0 || a.offset % kArenaAlignment != 0 || a.offset + a.bytes > plan.arena_bytes) {
      throw std::logic_error("memory plan: buffer '" + a.name + "' lies outside the arena or is misaligned");
    }
    for (size_t j = i + 1; j < plan.buffers.size(); ++j) {
      const PlannedBuffer& b = plan.buffers[j];
      const bool same_time = a.first <= b.last && b.first <= a.last;
      const bool same_bytes = a.offset < b.offset + b.bytes && b.offset < a.offset + a.bytes;
      if (same_time && same_bytes) throw std::logic_error("memory plan: live buffers '" + a.name + "' and '" + b.name + "' overlap");
    }
  }
}

std::string describe_memory_plan(const MemoryPlan& plan) {
  std::ostringstream out;
  out << "memory plan at " << plan.seq_len << " tokens: " << plan.buffers.size() << " buffers, arena " << plan.arena_bytes << " bytes vs "
      << plan.naive_bytes << " naive (" << (plan.naive_bytes > 0 ? 100.0 * static_cast<double>(plan.arena_bytes) / static_cast<double>(plan.naive_bytes) : 0.0)
      << "%), verified: no two live buffers overlap";
  return out.str();
}

}  // namespace loopvla
