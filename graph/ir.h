// The graph IR: one uniform node type in an arena, SSA values (a node is its own result),
// regions for the loop body, named weights held by reference into mapped checkpoint files.
//
// Shapes are concrete except for the sequence length, written S (kSeqDim) and bounded by the
// graph's seq_bound. Builders never compute values; they only infer types (graph/type_rules.h).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <variant>
#include <vector>

#include "graph/op_kind.h"
#include "runtime/dtype.h"
#include "runtime/io/byte_sink.h"

namespace loopvla {

inline constexpr int64_t kSeqDim = -1;  // the symbolic sequence length S

using ValueId = int32_t;
inline constexpr ValueId kNoValue = -1;

struct Type {
  DType dtype = DType::kF32;
  std::vector<int64_t> dims;  // kSeqDim marks S

  bool operator==(const Type&) const = default;
  int64_t rank() const { return static_cast<int64_t>(dims.size()); }
};

using AttrValue = std::variant<int64_t, double, std::string, std::vector<int64_t>, std::vector<double>>;
using Attributes = std::map<std::string, AttrValue>;

// A loop body: its arguments (carried values first, then the iteration index) and its nodes in
// execution order, ending with a yield.
struct Region {
  std::vector<ValueId> args;
  std::vector<ValueId> nodes;
};

struct Node {
  OpKind kind = OpKind::kInput;
  Type type;
  std::vector<ValueId> operands;
  Attributes attrs;
  std::string name;                // readable: "layers.5.attn.q"
  std::unique_ptr<Region> region;  // loop only
};

class MappedFile;

// A weight as the graph sees it: type and bytes, owned elsewhere (a mapped file).
struct WeightRef {
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  std::span<const std::byte> bytes;
  const MappedFile* file = nullptr;  // the mapping `bytes` lie in, when they come from a file
  // Set instead of `bytes` for a weight generated as it is written (a seeded head initialization):
  // its values never sit in memory, so only writers can use it; passes that read values refuse it.
  BytesProducer produce = nullptr;
};

// A weight's bytes, which must be resident (not a generated weight: std::logic_error).
std::span<const std::byte> resident_bytes(const WeightRef& w);
// A float weight's values converted to f32.
std::vector<float> weight_floats(const WeightRef& w);

class Graph {
 public:
  // Appends a node to the arena (not to any block) and returns its id.
  ValueId add_node(Node node);
  Node& node(ValueId id) { return nodes_.at(static_cast<size_t>(id)); }
  const Node& node(ValueId id) const { return nodes_.at(static_cast<size_t>(id)); }
  size_t arena_size() const { return nodes_.size(); }

  std::vector<ValueId>& top() { return top_; }  // top-level nodes in execution order
  const std::vector<ValueId>& top() const { return top_; }

  std::vector<std::pair<std::string, ValueId>>& outputs() { return outputs_; }
  const std::vector<std::pair<std::string, ValueId>>& outputs() const { return outputs_; }

  int64_t seq_bound() const { return seq_bound_; }
  void set_seq_bound(int64_t bound) { seq_bound_ = bound; }

  // Weights by name. keep_alive holds whatever owns the bytes (mapped files).
  void add_weight(const std::string& name, WeightRef ref);
  const WeightRef* find_weight(const std::string& name) const;
  void remove_weight(const std::string& name) { weights_.erase(name); }
  const std::map<std::string, WeightRef>& weights() const { return weights_; }
  void keep_alive(std::shared_ptr<const void> owner) { owners_.push_back(std::move(owner)); }

  // Graph-level attributes (architecture facts later stages need, e.g. the image token id).
  Attributes& attrs() { return attrs_; }
  const Attributes& attrs() const { return attrs_; }

 private:
  std::vector<Node> nodes_;
  std::vector<ValueId> top_;
  std::vector<std::pair<std::string, ValueId>> outputs_;
  std::map<std::string, WeightRef> weights_;
  std::vector<std::shared_ptr<const void>> owners_;
  Attributes attrs_;
  int64_t seq_bound_ = 4096;
};

// Attribute access with errors naming the node and attribute.
const AttrValue& require_attr(const Node& node, const std::string& key);
int64_t attr_int(const Node& node, const std::string& key);
double attr_float(const Node& node, const std::string& key);
const std::string& attr_string(const Node& node, const std::string& key);
const std::vector<int64_t>& attr_ints(const Node& node, const std::string& key);

std::string type_to_string(const Type& type);

}  // namespace loopvla
