#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include "graph/text_format.h"

namespace loopvla {
namespace {

bool is_plain_identifier(const std::string& s) {
  if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_')) return false;
  for (char c : s) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.')) return false;
  }
  return true;
}

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out + "\"";
}

std::string format_float(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".e") == std::string::npos) s += ".0";
  return s;
}

std::string format_attr(const AttrValue& v) {
  struct Visitor {
    std::string operator()(int64_t i) const { return std::to_string(i); }
    std::string operator()(double d) const { return format_float(d); }
    std::string operator()(const std::string& s) const { return quote(s); }
    std::string operator()(const std::vector<int64_t>& list) const {
      std::string s = "[";
      for (size_t i = 0; i < list.size(); ++i) s += (i ? ", " : "") + std::to_string(list[i]);
      return s + "]";
    }
    std::string operator()(const std::vector<double>& list) const {
      std::string s = "f[";
      for (size_t i = 0; i < list.size(); ++i) s += (i ? ", " : "") + format_float(list[i]);
      return s + "]";
    }
  };
  return std::visit(Visitor{}, v);
}

class Printer {
 public:
  explicit Printer(const Graph& g) : g_(g) {}

  std::string run() {
    out_ << "loopvla.graph 1\n";
    out_ << "seq_bound = " << g_.seq_bound() << "\n";
    for (const auto& [key, value] : g_.attrs()) out_ << "graph_attr " << key << " = " << format_attr(value) << "\n";
    print_block(g_.top(), 0);
    for (const auto& [name, id] : g_.outputs()) out_ << "output " << quote(name) << " = " << ref(id) << "\n";
    return out_.str();
  }

 private:
  std::string ref(ValueId id) {
    const auto it = numbers_.find(id);
    return it == numbers_.end() ? "%?" + std::to_string(id) : "%" + std::to_string(it->second);
  }
  std::string define(ValueId id) {
    numbers_[id] = next_++;
    return ref(id);
  }

  void print_block(const std::vector<ValueId>& nodes, int depth) {
    for (ValueId id : nodes) print_node(id, depth);
  }

  void print_node(ValueId id, int depth) {
    const Node& n = g_.node(id);
    const std::string indent(static_cast<size_t>(2 * depth), ' ');
    std::string operands;
    for (size_t i = 0; i < n.operands.size(); ++i) operands += (i ? ", " : "") + ref(n.operands[i]);
    if (n.kind == OpKind::kYield) {
      out_ << indent << "yield(" << operands << ")\n";
      return;
    }
    out_ << indent << define(id) << " = ";
    if (n.kind == OpKind::kWeight) {
      const std::string& name = std::get<std::string>(n.attrs.at("name"));
      out_ << "weight @" << (is_plain_identifier(name) ? name : quote(name)) << " : " << type_to_string(n.type);
    } else {
      out_ << op_kind_name(n.kind) << "(" << operands << ")";
      if (!n.attrs.empty()) {
        out_ << " {";
        bool first = true;
        for (const auto& [key, value] : n.attrs) {
          out_ << (first ? "" : ", ") << key << " = " << format_attr(value);
          first = false;
        }
        out_ << "}";
      }
      out_ << " : " << type_to_string(n.type);
    }
    if (!n.name.empty()) out_ << " " << quote(n.name);
    if (n.region) {
      out_ << " {\n" << indent << "  ^(";
      for (size_t i = 0; i < n.region->args.size(); ++i) {
        const ValueId a = n.region->args[i];
        out_ << (i ? ", " : "") << define(a) << " : " << type_to_string(g_.node(a).type);
      }
      out_ << ")\n";
      print_block(n.region->nodes, depth + 1);
      out_ << indent << "}";
    }
    out_ << "\n";
  }

  const Graph& g_;
  std::ostringstream out_;
  std::map<ValueId, int> numbers_;
  int next_ = 0;
};

}  // namespace

std::string print_graph(const Graph& graph) { return Printer(graph).run(); }

}  // namespace loopvla
