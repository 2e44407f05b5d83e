#include "passes/calibration_inputs.h"

#include <algorithm>

#include "interpreter/interpreter.h"
#include "interpreter/model_inputs.h"
#include "runtime/error.h"
#include "runtime/io/tensor_io.h"

namespace loopvla {

std::map<std::string, Activations> gather_activations(Graph& graph, const std::string& calibration_path, const QuantizeOptions& options,
                                                      int64_t max_rows) {
  const auto file = read_tensor_file(calibration_path);
  const auto ids = file.find("input_ids");
  if (ids == file.end() || ids->second.dtype != DType::kI64 || ids->second.shape.empty() || ids->second.shape.size() > 2) {
    throw InputError(calibration_path + ": needs 'input_ids' as an integer tensor [samples, S] or [S]");
  }
  const int64_t samples = ids->second.shape.size() == 2 ? ids->second.shape[0] : 1;
  RunOptions run;
  std::map<ValueId, std::vector<std::string>> weights_of_input;  // one input may feed several linears
  for (ValueId linear : quantizable_linears(graph, options)) {
    run.capture.insert(graph.node(linear).operands[0]);
    weights_of_input[graph.node(linear).operands[0]].push_back(attr_string(graph.node(graph.node(linear).operands[1]), "name"));
  }
  std::map<std::string, std::vector<float>> rows;
  const Interpreter interpreter(graph);
  for (int64_t s = 0; s < samples; ++s) {
    std::map<std::string, HostTensor> inputs;
    for (const auto& [name, t] : file) {  // sample s of every per-sample tensor
      HostTensor one = t;
      if (samples > 1 || ids->second.shape.size() == 2) {
        one.shape.erase(one.shape.begin());
        const size_t width = static_cast<size_t>(one.element_count());
        if (!t.f32.empty()) one.f32.assign(t.f32.begin() + static_cast<long>(s * width), t.f32.begin() + static_cast<long>((s + 1) * width));
        if (!t.i64.empty()) one.i64.assign(t.i64.begin() + static_cast<long>(s * width), t.i64.begin() + static_cast<long>((s + 1) * width));
      }
      inputs[name] = std::move(one);
    }
    complete_inputs(graph, inputs);
    const auto traced = interpreter.run_traced(inputs, run);
    for (const auto& [value, data] : traced.captured) {
      for (const std::string& weight : weights_of_input.at(value)) rows[weight].insert(rows[weight].end(), data.begin(), data.end());
    }
  }
  std::map<std::string, Activations> out;
  for (auto& [weight, data] : rows) {
    const int64_t width = graph.find_weight(weight)->shape[1];
    const int64_t total = static_cast<int64_t>(data.size()) / width;
    const int64_t stride = std::max<int64_t>(1, (total + max_rows - 1) / max_rows);
    Activations& a = out[weight];
    for (int64_t r = 0; r < total; r += stride, ++a.samples) a.rows.insert(a.rows.end(), data.begin() + r * width, data.begin() + (r + 1) * width);
  }
  return out;
}

}  // namespace loopvla
