#include "passes/flops.h"

#include "graph/ops.h"
#include "graph/rewrite.h"

namespace loopvla {
namespace {

int64_t concrete(int64_t d, int64_t seq) { return d == kSeqDim ? seq : d; }

double node_flops(const Graph& g, const Node& n, int64_t seq) {
  const OpInfo& info = op_info(n.kind);
  if (info.flops == FlopRule::kWeightProduct) {
    const Type& x = g.node(n.operands[0]).type;
    const Type& w = g.node(n.operands[static_cast<size_t>(info.weight_operand)]).type;
    double rows = 1;
    for (size_t i = 0; i + 1 < x.dims.size(); ++i) rows *= static_cast<double>(concrete(x.dims[i], seq));
    return 2.0 * rows * static_cast<double>(w.dims[0]) * static_cast<double>(w.dims[1]);
  }
  if (info.flops == FlopRule::kAttention) {
    const Type& q = g.node(n.operands[0]).type;
    const Type& k = g.node(n.operands[1]).type;
    return 4.0 * static_cast<double>(concrete(q.dims[0], seq)) * static_cast<double>(concrete(k.dims[0], seq)) *
           static_cast<double>(q.dims[1]) * static_cast<double>(q.dims[2]);
  }
  if (info.flops == FlopRule::kSegmentAttention) {
    const Type& q = g.node(n.operands[0]).type;
    double total = 0;
    for (int64_t len : attr_ints(n, "segments")) total += 4.0 * static_cast<double>(len) * static_cast<double>(len) * static_cast<double>(q.dims[1]) * static_cast<double>(q.dims[2]);
    return total;
  }
  return 0;
}

}  // namespace

FlopCount count_flops(const Graph& graph, int64_t seq_len) {
  FlopCount out;
  // Loop bodies are walked once: per-iteration costs, scaled by FlopCount::at_iterations.
  for_each_node_with_loop(graph, [&](ValueId id, ValueId loop) {
    const Node& n = graph.node(id);
    const double f = node_flops(graph, n, seq_len);
    if (f == 0) return;
    if (n.name.rfind("heads.", 0) == 0) out.heads += f;
    else if (n.name.rfind("vision.", 0) == 0) out.vision += f;
    else if (n.name.rfind("layers.", 0) == 0) (loop != kNoValue ? out.loop_layers : out.anchors) += f;
    else out.other += f;
  });
  return out;
}

}  // namespace loopvla
