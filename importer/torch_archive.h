// PyTorch checkpoints (`torch.save(state_dict, "x.pt")`, torch >= 1.6 and 2.x) as named tensor
// views into the memory-mapped file: nothing is copied and nothing of the pickle is executed.
//
// Layout: a zip archive (importer/zip_archive.h) whose records all sit in one folder, the
// "prefix" (the file's stem when torch saved to a path, "archive" when it saved to a buffer):
//   <prefix>/data.pkl            the object, pickled (importer/torch_pickle.h)
//   <prefix>/data/<key>          one storage's raw bytes, little-endian, 64-byte aligned
//   <prefix>/version             "3\n" (or .data/version); required, as torch.load requires it
//   <prefix>/byteorder           "little" (torch >= 2.1; checked when present: big-endian fails)
//   <prefix>/.format_version, .storage_alignment, .data/serialization_id   (torch >= 2.5; ignored)
// A tensor is a contiguous view of its storage: elements [storage_offset, +numel) of record
// data/<key>. Several tensors may view one storage (a tied lm_head); each gets its own TensorInfo
// over the same bytes. The small records read for their content (data.pkl, version, byteorder)
// are CRC-checked; storages are not (that would read gigabytes before any use).
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "runtime/io/safetensors.h"
#include "runtime/mapped_file.h"

namespace loopvla {

struct TorchArchiveContents {
  std::string prefix;               // the records' folder
  std::vector<TensorInfo> tensors;  // pickle order; begin/end are byte offsets in the file
  std::string wrapper_key;          // set when the state dict was nested ({"state_dict": {...}})
};

// Parses and validates the whole file image `file`; `label` names it in errors. Throws InputError.
// Exposed separately from the mapping so the fuzzer can drive it.
TorchArchiveContents parse_torch_archive(std::span<const std::byte> file, const std::string& label);

class TorchArchive {
 public:
  explicit TorchArchive(const std::string& path);

  const std::string& path() const { return map_->path(); }
  const MappedFile& mapping() const { return *map_; }
  const TorchArchiveContents& contents() const { return contents_; }
  const std::vector<TensorInfo>& tensors() const { return contents_.tensors; }
  uint64_t file_size() const { return map_->bytes().size(); }

 private:
  std::unique_ptr<MappedFile> map_;
  TorchArchiveContents contents_;
};

}  // namespace loopvla
