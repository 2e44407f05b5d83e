#include "interpreter/kernel_params.h"

#include "runtime/error.h"

namespace loopvla {

kernels::RopeParams rope_params_of(const Node& n, int64_t head_dim) {
  kernels::RopeParams p;
  p.theta = attr_float(n, "theta");
  p.head_dim = head_dim;
  const std::string& type = attr_string(n, "rope_type");
  if (type == "linear")
    p.scaling = kernels::RopeParams::Scaling::kLinear;
  else if (type == "llama3")
    p.scaling = kernels::RopeParams::Scaling::kLlama3;
  else if (type != "default")
    throw InputError("graph: rope '" + n.name + "' has unknown rope_type '" + type + "'");
  if (p.scaling != kernels::RopeParams::Scaling::kNone) p.factor = attr_float(n, "factor");
  if (p.scaling == kernels::RopeParams::Scaling::kLlama3) {
    p.low_freq_factor = attr_float(n, "low_freq_factor");
    p.high_freq_factor = attr_float(n, "high_freq_factor");
    p.original_max_positions = attr_float(n, "original_max_positions");
  }
  if (n.attrs.count("mrope_section")) {
    p.mrope_section = attr_ints(n, "mrope_section");
    p.mrope_interleaved = attr_int(n, "mrope_interleaved") != 0;
  }
  return p;
}

}  // namespace loopvla
