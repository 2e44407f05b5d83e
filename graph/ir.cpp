#include "graph/ir.h"

#include <stdexcept>

#include "runtime/error.h"

namespace loopvla {

ValueId Graph::add_node(Node node) {
  nodes_.push_back(std::move(node));
  return static_cast<ValueId>(nodes_.size() - 1);
}

void Graph::add_weight(const std::string& name, WeightRef ref) { weights_[name] = std::move(ref); }

std::span<const std::byte> resident_bytes(const WeightRef& w) {
  if (w.produce) throw std::logic_error("graph: a weight generated at write time has no resident values");
  return w.bytes;
}

std::vector<float> weight_floats(const WeightRef& w) {
  const std::span<const std::byte> bytes = resident_bytes(w);
  std::vector<float> v(bytes.size() / dtype_size(w.dtype));
  convert_to_f32(w.dtype, bytes.data(), v.data(), v.size());
  return v;
}

const WeightRef* Graph::find_weight(const std::string& name) const {
  const auto it = weights_.find(name);
  return it == weights_.end() ? nullptr : &it->second;
}

const AttrValue& require_attr(const Node& node, const std::string& key) {
  const auto it = node.attrs.find(key);
  if (it == node.attrs.end()) {
    throw InputError("graph: " + std::string(op_kind_name(node.kind)) + " '" + node.name + "' lacks attribute '" + key + "'");
  }
  return it->second;
}

namespace {
template <typename T>
const T& typed_attr(const Node& node, const std::string& key, const char* what) {
  const AttrValue& v = require_attr(node, key);
  if (const T* p = std::get_if<T>(&v)) return *p;
  throw InputError("graph: " + std::string(op_kind_name(node.kind)) + " '" + node.name + "' attribute '" + key + "' must be " + what);
}
}  // namespace

int64_t attr_int(const Node& node, const std::string& key) { return typed_attr<int64_t>(node, key, "an integer"); }
double attr_float(const Node& node, const std::string& key) {
  const AttrValue& v = require_attr(node, key);
  if (const auto* i = std::get_if<int64_t>(&v)) return static_cast<double>(*i);
  return typed_attr<double>(node, key, "a number");
}
const std::string& attr_string(const Node& node, const std::string& key) { return typed_attr<std::string>(node, key, "a string"); }
const std::vector<int64_t>& attr_ints(const Node& node, const std::string& key) {
  return typed_attr<std::vector<int64_t>>(node, key, "a list of integers");
}

std::string type_to_string(const Type& type) {
  std::string name(dtype_name(type.dtype));
  for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  std::string s = name + "[";
  for (size_t i = 0; i < type.dims.size(); ++i) {
    if (i) s += ", ";
    s += type.dims[i] == kSeqDim ? "S" : std::to_string(type.dims[i]);
  }
  return s + "]";
}

}  // namespace loopvla
