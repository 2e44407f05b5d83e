// Run/verify inputs and outputs as safetensors files of named tensors (input_ids, position_ids,
// hidden_states, logits, ...). Float tensors are read as f32 (from F32/F16/BF16/F64/F8),
// integer tensors as i64; outputs are written as F32 / I64.
#pragma once

#include <map>
#include <string>

#include "runtime/host_tensor.h"

namespace loopvla {

std::map<std::string, HostTensor> read_tensor_file(const std::string& path);
void write_tensor_file(const std::string& path, const std::map<std::string, HostTensor>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

}  // namespace loopvla
