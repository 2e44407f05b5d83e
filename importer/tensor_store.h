// All tensors of a checkpoint by name, whether it is one safetensors file or a sharded set
// described by model.safetensors.index.json. Owns the mapped files; tensors are views into them.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "runtime/io/safetensors.h"

namespace loopvla {

struct TensorRef {
  const SafetensorsFile* file = nullptr;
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

  // Renames every tensor to `new_name(name)`; an empty name drops the tensor from the table (its
  // file stays mapped). Two tensors given one name is an InputError naming both.
  void rename(const std::function<std::string(const std::string&)>& new_name);

  const TensorRef* find(const std::string& name) const;
  const std::map<std::string, TensorRef>& tensors() const { return tensors_; }
  const std::vector<std::unique_ptr<SafetensorsFile>>& files() const { return files_; }
  const std::vector<std::string>& notes() const { return notes_; }
  uint64_t bytes_on_disk() const;

 private:
  std::vector<std::unique_ptr<SafetensorsFile>> files_;
  std::map<std::string, TensorRef> tensors_;
  std::vector<std::string> notes_;
};

}  // namespace loopvla
