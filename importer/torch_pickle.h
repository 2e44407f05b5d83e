// An allow-list unpickler for exactly what torch.save writes for a state dict (data.pkl).
//
// It interprets the pickle opcodes torch 1.x and 2.x emit (protocol 2; the protocol 3-4 framing,
// memo and string opcodes are also understood) into plain values, and it never imports or calls
// anything: the only globals it knows are
//   collections.OrderedDict                     -> an empty dict
//   torch._utils._rebuild_tensor_v2             -> a tensor view of a storage
//   torch._utils._rebuild_parameter             -> the tensor it wraps
//   torch.<Name>Storage (as persistent-id type) -> an element type (F32/F16/BF16 accepted;
//                                                  any other storage type fails naming the tensor)
// Any other global, an unknown opcode, a malformed persistent id, a non-string dict key or a
// value that is not a tensor is an InputError naming the file, the byte offset or the tensor.
//
// Accepted shapes of the whole object: {name: tensor, ...} (dict or OrderedDict; the `_metadata`
// attribute that Module.state_dict() attaches via BUILD is ignored), or a one-entry wrapper
// {"state_dict" | "model" | "module": {name: tensor, ...}} as training scripts often save.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "runtime/dtype.h"

namespace loopvla {

// The persistent id ('storage', torch.<type>Storage, key, location, numel) of one storage.
struct PickledStorage {
  std::string type_name;       // "FloatStorage", "LongStorage", ...
  std::optional<DType> dtype;  // set only for the accepted types
  std::string key;             // the record data/<key>
  std::string location;        // "cpu", "cuda:0", ... (informational: bytes are read from the file)
  uint64_t numel = 0;          // elements of the storage's type
};

struct PickledTensor {
  std::string name;
  PickledStorage storage;
  uint64_t storage_offset = 0;  // in elements
  std::vector<int64_t> shape;
  std::vector<int64_t> stride;
};

struct TorchStateDict {
  std::vector<PickledTensor> tensors;  // in pickle order
  std::string wrapper_key;             // "state_dict", "model" or "module" when the dict was nested
};

// Interprets `pickle` (the bytes of data.pkl) and checks every tensor's view: strides row-major
// for its shape (size-1 dimensions excepted), element count without overflow, accepted dtype.
// It does not look at storage records; the archive reader checks views against them.
TorchStateDict parse_torch_pickle(std::span<const std::byte> pickle, const std::string& label);

}  // namespace loopvla
