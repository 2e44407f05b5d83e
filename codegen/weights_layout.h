// Which bytes the packed weights file of a generated runtime holds, where, and in which layout;
// and the writer of that file (runtime/packed_weights.h documents its header).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "graph/ir.h"

namespace loopvla::codegen {

// How generated code reads a constant: as plain row-major floats, as a linear layer's weights
// (kernels::pack_linear_weights layout), for the integer payload and scales of a quantized weight
// read as floats by some op, as the stored bytes (decoded at open), for a quantized linear
// weight, as the codes and scales of kernels::pack_quantized_linear (kept quantized in memory),
// for a BF16 linear weight of a bf16-precision graph, as kernels::pack_bf16_linear_weights
// panels of its own bits (never expanded to f32), and for a BF16 embedding table as its own
// bf16 rows (kernels::embed_bf16 widens the gathered rows).
enum class Layout : uint8_t { kFloats, kLinear, kRaw, kQuantizedCodes, kQuantizedScales, kBf16Linear, kBf16Rows };

// What a quantized-panel entry is packed from: the dequantize node's payload and scale weights.
struct QuantizedSource {
  std::string payload, scale;
  int64_t rows = 0, cols = 0, group = 0;
  int bits = 0;
};

struct ConstantUse {
  bool plain = false;   // read as floats by some op
  bool linear = false;  // the weight operand of a linear or gate_up_swiglu
  bool bf16 = false;    // linear, multiplied in the bf16 GEMM (Layout::kBf16Linear)
  // A BF16 weight whose only float reads are as an embed's table (operand 0): kept as its bf16
  // rows (Layout::kBf16Rows), as the interpreter keeps it (gather_bf16_rows), never plain. Reads
  // as a linear weight (a tied lm_head) keep their own entry beside it.
  bool bf16_rows = false;
};

// Whether the graph computes its BF16 linears in bf16 (graph attribute `precision`, set by
// `optimize --precision bf16`; absent means f32).
bool computes_bf16(const Graph& graph);

// Every weight and dequantize node the graph's ops read, with how they read it. A linear weight
// operand must be a constant: generated code packs weights once, not per step. With bf16
// precision a linear weight that is a BF16 constant runs the bf16 GEMM, as in the interpreter.
// A BF16 embedding table read as floats by nothing else is marked bf16_rows, whatever the precision.
std::map<ValueId, ConstantUse> constant_uses(const Graph& graph);

struct PackedEntry {
  std::string weight;  // the graph weight's name
  Layout layout = Layout::kFloats;
  std::vector<int64_t> shape;
  int64_t offset = 0;  // in the payload, a multiple of 64
  int64_t bytes = 0;
  QuantizedSource quantized = {};  // kQuantizedCodes and kQuantizedScales only
};

struct WeightsLayout {
  std::vector<PackedEntry> entries;
  int64_t payload_bytes = 0;
  uint64_t hash = 0;  // of every entry's name, layout, shape, offset and size

  const PackedEntry& find(const std::string& weight, Layout layout) const;
};

WeightsLayout layout_weights(const Graph& graph, const std::map<ValueId, ConstantUse>& uses);

// Writes the packed file atomically (converted to f32 or bf16 panels and packed, or copied as
// stored, on the way; two passes over the weights, the first for the checksum, so memory stays at
// one tensor).
void write_packed_weights(const Graph& graph, const WeightsLayout& layout, const std::string& path);

}  // namespace loopvla::codegen
