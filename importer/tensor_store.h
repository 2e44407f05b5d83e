// All tensors of a checkpoint by name, whether it is one safetensors file, a sharded set
// described by model.safetensors.index.json, or a PyTorch .pt archive. Owns the mapped files;
// tensors are views into them.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "importer/torch_archive.h"
#include "runtime/io/safetensors.h"

namespace loopvla {

// The file a tensor's bytes are in, whatever its format. Users need its path (errors), its
// mapping (zero-copy writes) and where the TensorInfo offsets count from: the data buffer after
// the header in a safetensors file, the file's first byte in a .pt archive.
class TensorFile {
 public:
  TensorFile(const MappedFile& mapping, uint64_t data_start) : mapping_(&mapping), data_start_(data_start) {}

  const std::string& path() const { return mapping_->path(); }
  const MappedFile& mapping() const { return *mapping_; }
  uint64_t data_start() const { return data_start_; }
  std::span<const std::byte> data(const TensorInfo& t) const {
    return mapping_->bytes().subspan(data_start_ + t.begin, t.byte_size());
  }

 private:
  const MappedFile* mapping_;
  uint64_t data_start_;
};

struct TensorRef {
  const TensorFile* file = nullptr;
  const TensorInfo* info = nullptr;

  std::span<const std::byte> bytes() const { return file->data(*info); }
  const std::string& name() const { return info->name; }
};

class TensorStore {
 public:
  static TensorStore open_file(const std::string& path);
  // Every mapped tensor must be in its shard, none in two shards, none in a shard but not in the index.
  static TensorStore open_index(const std::string& index_path);
  // model.safetensors.index.json if present, else model.safetensors.
  static TensorStore open_directory(const std::string& dir);
  // A torch.save zip archive (.pt) of a flat state dict; tied tensors share bytes.
  static TensorStore open_torch_archive(const std::string& path);

  // Renames every tensor to `new_name(name)`; an empty name drops the tensor from the table (its
  // file stays mapped). Two tensors given one name is an InputError naming both.
  void rename(const std::function<std::string(const std::string&)>& new_name);

  const TensorRef* find(const std::string& name) const;
  const std::map<std::string, TensorRef>& tensors() const { return tensors_; }
  // The safetensors files (empty for a .pt store); sources() lists every file of either kind.
  const std::vector<std::unique_ptr<SafetensorsFile>>& files() const { return files_; }
  const std::vector<std::unique_ptr<TensorFile>>& sources() const { return sources_; }
  const std::vector<std::string>& notes() const { return notes_; }
  uint64_t bytes_on_disk() const;

 private:
  const TensorFile* add_source(const MappedFile& mapping, uint64_t data_start);

  std::vector<std::unique_ptr<SafetensorsFile>> files_;
  std::vector<std::unique_ptr<TorchArchive>> archives_;
  std::vector<std::unique_ptr<TensorFile>> sources_;  // one per file above, in the same order
  std::map<std::string, TensorRef> tensors_;
  std::vector<std::string> notes_;
};

// One checkpoint file chosen by its suffix: .safetensors, or .pt / .pth (a torch.save archive).
TensorStore open_checkpoint_file(const std::string& path);

}  // namespace loopvla
