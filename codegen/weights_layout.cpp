#include "codegen/weights_layout.h"

#include "graph/ops.h"

#include <cstring>
#include <functional>
#include <stdexcept>
#include <variant>

#include "runtime/error.h"
#include "runtime/host_tensor.h"
#include "runtime/io/atomic_file.h"
#include "runtime/kernels.h"
#include "runtime/packed_weights.h"
#include "runtime/random.h"

namespace loopvla::codegen {
namespace {

bool is_constant(const Node& n) { return n.kind == OpKind::kWeight || n.kind == OpKind::kDequantize; }

// An embed reading a BF16 weight constant as its table: the rows it gathers are widened exactly,
// so the table need not be held as f32 (the interpreter's rule: run_embed, gather_bf16_rows).
bool is_bf16_table_read(const Node& reader, size_t operand_index, const Node& operand) {
  return reader.kind == OpKind::kEmbed && operand_index == 0 && operand.kind == OpKind::kWeight && operand.type.dtype == DType::kBF16;
}

void note_uses(const Graph& g, const std::vector<ValueId>& block, bool bf16, std::map<ValueId, ConstantUse>& uses) {
  for (ValueId id : block) {
    const Node& n = g.node(id);
    if (n.region) note_uses(g, n.region->nodes, bf16, uses);
    if (n.kind == OpKind::kDequantize) continue;  // its operands are read raw, at open
    for (size_t i = 0; i < n.operands.size(); ++i) {
      const Node& operand = g.node(n.operands[i]);
      const bool weight_operand = static_cast<int>(i) == op_info(n.kind).weight_operand;
      if (weight_operand && !is_constant(operand)) {
        throw InputError("codegen: '" + n.name + "' multiplies by a computed value; generated runtimes need constant linear weights");
      }
      if (!is_constant(operand)) continue;
      ConstantUse& use = uses[n.operands[i]];
      if (is_bf16_table_read(n, i, operand)) {
        use.bf16_rows = true;
      } else {
        (weight_operand ? use.linear : use.plain) = true;
      }
      // The interpreter's rule (interpreter/interpreter.cpp, pack_bf16_linear_weights): a BF16
      // weight constant, not a quantized one.
      if (weight_operand && bf16 && operand.kind == OpKind::kWeight && operand.type.dtype == DType::kBF16) use.bf16 = true;
    }
  }
}

const char* layout_name(Layout l) {
  switch (l) {
    case Layout::kFloats: return "f32";
    case Layout::kLinear: return "linear";
    case Layout::kRaw: return "raw";
    case Layout::kQuantizedCodes: return "quantized-codes";
    case Layout::kQuantizedScales: return "quantized-scales";
    case Layout::kBf16Linear: return "bf16-linear";
    case Layout::kBf16Rows: return "bf16-rows";
  }
  return "?";
}

// The codes or the scales of a quantized linear weight in panel order (only the one asked for).
std::vector<std::byte> quantized_panel_bytes(const Graph& g, const PackedEntry& e) {
  const QuantizedSource& q = e.quantized;
  const auto* payload = reinterpret_cast<const uint8_t*>(resident_bytes(*g.find_weight(q.payload)).data());
  const std::vector<float> scale = weight_floats(*g.find_weight(q.scale));
  std::vector<std::byte> out(static_cast<size_t>(e.bytes));
  if (e.layout == Layout::kQuantizedCodes) {
    kernels::pack_quantized_linear(payload, scale.data(), q.rows, q.cols, q.bits, q.group, reinterpret_cast<uint8_t*>(out.data()), nullptr);
  } else {
    kernels::pack_quantized_linear(payload, scale.data(), q.rows, q.cols, q.bits, q.group, nullptr, reinterpret_cast<float*>(out.data()));
  }
  return out;
}


// The entry's payload bytes: converted, packed or copied.
std::vector<std::byte> entry_bytes(const Graph& g, const PackedEntry& e) {
  const WeightRef& ref = *g.find_weight(e.weight);
  if (e.layout == Layout::kQuantizedCodes || e.layout == Layout::kQuantizedScales) return quantized_panel_bytes(g, e);
  std::vector<std::byte> out(static_cast<size_t>(e.bytes));
  if (e.layout == Layout::kRaw || e.layout == Layout::kBf16Rows) {  // the stored bytes: bf16 rows are the tensor's own bits
    const std::span<const std::byte> bytes = resident_bytes(ref);
    if (bytes.size() != out.size()) throw std::logic_error("codegen: @" + e.weight + " holds " + std::to_string(bytes.size()) + " bytes, its entry " + std::to_string(out.size()));
    std::memcpy(out.data(), bytes.data(), bytes.size());
    return out;
  }
  if (e.layout == Layout::kBf16Linear) {
    const std::span<const std::byte> bytes = resident_bytes(ref);
    std::vector<uint16_t> bits(bytes.size() / sizeof(uint16_t));
    std::memcpy(bits.data(), bytes.data(), bits.size() * sizeof(uint16_t));  // the mapping may be unaligned
    kernels::pack_bf16_linear_weights(bits.data(), ref.shape[0], ref.shape[1], reinterpret_cast<uint16_t*>(out.data()));
    return out;
  }
  const std::vector<float> plain = weight_floats(ref);
  if (e.layout == Layout::kFloats) {
    std::memcpy(out.data(), plain.data(), plain.size() * sizeof(float));
  } else {
    kernels::pack_linear_weights(plain.data(), ref.shape[0], ref.shape[1], reinterpret_cast<float*>(out.data()));
  }
  return out;
}

}  // namespace

bool computes_bf16(const Graph& graph) {
  const auto it = graph.attrs().find("precision");
  return it != graph.attrs().end() && std::holds_alternative<std::string>(it->second) && std::get<std::string>(it->second) == "bf16";
}

std::map<ValueId, ConstantUse> constant_uses(const Graph& graph) {
  std::map<ValueId, ConstantUse> uses;
  note_uses(graph, graph.top(), computes_bf16(graph), uses);
  for (auto& [id, use] : uses) {
    if (use.bf16_rows && use.plain) use.bf16_rows = false;  // an f32 copy is held anyway: the embed reads it
  }
  return uses;
}

const PackedEntry& WeightsLayout::find(const std::string& weight, Layout layout) const {
  for (const PackedEntry& e : entries) {
    if (e.weight == weight && e.layout == layout) return e;
  }
  throw std::logic_error("codegen: no packed entry for " + weight + " (" + layout_name(layout) + ")");
}

WeightsLayout layout_weights(const Graph& graph, const std::map<ValueId, ConstantUse>& uses) {
  WeightsLayout layout;
  auto place = [&](PackedEntry e) {
    for (const PackedEntry& o : layout.entries) if (o.weight == e.weight && o.layout == e.layout) return;
    const int64_t align = static_cast<int64_t>(kPackedWeightsAlignment);
    e.offset = layout.payload_bytes;
    layout.payload_bytes += (e.bytes + align - 1) / align * align;
    layout.entries.push_back(std::move(e));
  };
  auto weight_ref = [&](const std::string& weight) {
    const WeightRef* ref = graph.find_weight(weight);
    if (ref == nullptr) throw std::logic_error("codegen: weight @" + weight + " has no bytes");
    return ref;
  };
  auto add = [&](const std::string& weight, Layout l) {
    const WeightRef* ref = weight_ref(weight);
    if (l != Layout::kRaw && !is_float_dtype(ref->dtype)) throw InputError("codegen: weight @" + weight + " is not a float tensor");
    const bool linear = l == Layout::kLinear || l == Layout::kBf16Linear;
    if (linear && ref->shape.size() != 2) throw InputError("codegen: linear weight @" + weight + " is not 2-D");
    if (l == Layout::kBf16Linear && ref->dtype != DType::kBF16) throw std::logic_error("codegen: bf16 linear weight @" + weight + " is not BF16");
    if (l == Layout::kBf16Rows && (ref->dtype != DType::kBF16 || ref->shape.size() != 2)) {
      throw std::logic_error("codegen: bf16 embedding table @" + weight + " is not a 2-D BF16 tensor");
    }
    const int64_t bytes = l == Layout::kRaw        ? static_cast<int64_t>(resident_bytes(*ref).size())
                          : l == Layout::kFloats   ? element_count(ref->shape) * 4
                          : l == Layout::kBf16Rows ? element_count(ref->shape) * 2
                          : l == Layout::kLinear   ? kernels::packed_linear_floats(ref->shape[0], ref->shape[1]) * 4
                                                   : kernels::packed_bf16_linear_elements(ref->shape[0], ref->shape[1]) * 2;
    place({weight, l, ref->shape, 0, bytes});
  };
  // A quantized linear weight stays quantized: its codes and scales in the fast path's panel order.
  auto add_quantized = [&](const Node& n) {
    QuantizedSource q{attr_string(graph.node(n.operands[0]), "name"), attr_string(graph.node(n.operands[1]), "name"), n.type.dims[0], n.type.dims[1]};
    const bool int8 = attr_string(n, "format") == "int8";
    q.bits = int8 ? 8 : 4;
    q.group = int8 ? q.cols : attr_int(n, "group");
    place({q.payload, Layout::kQuantizedCodes, weight_ref(q.payload)->shape, 0, kernels::quantized_panel_code_bytes(q.rows, q.cols, q.bits), q});
    place({q.scale, Layout::kQuantizedScales, weight_ref(q.scale)->shape, 0, kernels::quantized_panel_scale_floats(q.rows, q.cols, q.group) * 4, q});
  };
  for (const auto& [id, use] : uses) {
    const Node& n = graph.node(id);
    if (n.kind == OpKind::kDequantize) {
      if (use.plain) for (ValueId part : n.operands) add(attr_string(graph.node(part), "name"), Layout::kRaw);
      if (use.linear) add_quantized(n);
      continue;
    }
    const std::string& name = attr_string(n, "name");
    if (use.plain) add(name, Layout::kFloats);
    if (use.bf16_rows) add(name, Layout::kBf16Rows);
    if (use.linear) add(name, use.bf16 ? Layout::kBf16Linear : Layout::kLinear);
  }
  std::string description = "loopvla packed weights v" + std::to_string(kPackedWeightsVersion) + "\n";
  for (const PackedEntry& e : layout.entries) {
    description += e.weight + " " + layout_name(e.layout) + " [";
    for (int64_t d : e.shape) description += std::to_string(d) + ",";
    description += "] " + std::to_string(e.offset) + " " + std::to_string(e.bytes) + "\n";
  }
  layout.hash = stable_hash(description);
  return layout;
}

void write_packed_weights(const Graph& graph, const WeightsLayout& layout, const std::string& path) {
  const std::vector<std::byte> zeros(kPackedWeightsAlignment);
  auto for_each_piece = [&](const std::function<void(const std::byte*, size_t)>& consume) {
    int64_t at = 0;
    for (const PackedEntry& e : layout.entries) {
      const std::vector<std::byte> bytes = entry_bytes(graph, e);
      consume(bytes.data(), bytes.size());
      at = e.offset + e.bytes;
      const int64_t padded = (at + static_cast<int64_t>(zeros.size()) - 1) / static_cast<int64_t>(zeros.size()) * static_cast<int64_t>(zeros.size());
      consume(zeros.data(), static_cast<size_t>(padded - at));
    }
  };
  PackedChecksum checksum;
  for_each_piece([&](const std::byte* data, size_t size) { checksum.update(data, size); });
  std::byte header[kPackedWeightsHeaderBytes];
  packed_weights_header(layout.hash, static_cast<uint64_t>(layout.payload_bytes), checksum.finish(), header);
  AtomicFile file(path);
  file.write(std::span<const std::byte>(header, sizeof header));
  for_each_piece([&](const std::byte* data, size_t size) { file.write(std::span<const std::byte>(data, size)); });
  file.commit();
}

}  // namespace loopvla::codegen
