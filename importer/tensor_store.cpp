#include "importer/tensor_store.h"

#include <filesystem>
#include <set>

#include "importer/json_file.h"
#include "runtime/error.h"

namespace loopvla {
namespace fs = std::filesystem;

namespace {

// Shard names come from an untrusted file: only plain file names inside the checkpoint directory.
void check_shard_name(const std::string& index_path, const std::string& tensor, const std::string& shard) {
  const fs::path p(shard);
  if (shard.empty() || p.has_parent_path() || p.is_absolute() || shard == "." || shard == "..") {
    throw InputError(index_path + ": tensor '" + tensor + "' maps to '" + shard + "', which is not a file name in the checkpoint directory");
  }
}

}  // namespace

const TensorFile* TensorStore::add_source(const MappedFile& mapping, uint64_t data_start) {
  sources_.push_back(std::make_unique<TensorFile>(mapping, data_start));
  return sources_.back().get();
}

TensorStore TensorStore::open_file(const std::string& path) {
  TensorStore store;
  store.files_.push_back(std::make_unique<SafetensorsFile>(path));
  const SafetensorsFile* file = store.files_.back().get();
  const TensorFile* source = store.add_source(file->mapping(), file->header().data_start);
  for (const auto& info : file->tensors()) store.tensors_.emplace(info.name, TensorRef{source, &info});
  return store;
}

TensorStore TensorStore::open_torch_archive(const std::string& path) {
  TensorStore store;
  store.archives_.push_back(std::make_unique<TorchArchive>(path));
  const TorchArchive* archive = store.archives_.back().get();
  const TensorFile* source = store.add_source(archive->mapping(), 0);  // archive offsets are file offsets
  for (const auto& info : archive->tensors()) store.tensors_.emplace(info.name, TensorRef{source, &info});
  if (!archive->contents().wrapper_key.empty()) {
    store.notes_.push_back("the state dict was read from the '" + archive->contents().wrapper_key + "' entry of " + path);
  }
  return store;
}

TensorStore TensorStore::open_index(const std::string& index_path) {
  const nlohmann::json index = read_json_file(index_path);
  if (!index.is_object() || !index.contains("weight_map") || !index["weight_map"].is_object()) {
    throw InputError(index_path + ": missing object 'weight_map'");
  }
  std::map<std::string, std::string> shard_of;  // tensor -> shard file name
  std::set<std::string> shard_names;
  for (const auto& [tensor, shard] : index["weight_map"].items()) {
    if (!shard.is_string()) throw InputError(index_path + ": weight_map entry for '" + tensor + "' is not a string");
    check_shard_name(index_path, tensor, shard.get<std::string>());
    shard_of[tensor] = shard.get<std::string>();
    shard_names.insert(shard.get<std::string>());
  }

  const fs::path dir = fs::path(index_path).parent_path();
  TensorStore store;
  for (const auto& shard : shard_names) {
    store.files_.push_back(std::make_unique<SafetensorsFile>((dir / shard).string()));
    const SafetensorsFile* file = store.files_.back().get();
    const TensorFile* source = store.add_source(file->mapping(), file->header().data_start);
    for (const auto& info : file->tensors()) {
      const auto mapped = shard_of.find(info.name);
      if (mapped == shard_of.end()) {
        throw InputError(file->path() + ": tensor '" + info.name + "' is not listed in " + index_path);
      }
      if (store.tensors_.count(info.name) != 0) {
        throw InputError(file->path() + ": tensor '" + info.name + "' is also in " + store.tensors_[info.name].file->path());
      }
      if (mapped->second != shard) {
        throw InputError(file->path() + ": tensor '" + info.name + "' is mapped to " + mapped->second + " in the index");
      }
      store.tensors_.emplace(info.name, TensorRef{source, &info});
    }
  }
  for (const auto& [tensor, shard] : shard_of) {
    if (store.tensors_.count(tensor) == 0) {
      throw InputError(index_path + ": tensor '" + tensor + "' is mapped to " + shard + " but that shard does not hold it");
    }
  }
  for (const auto& entry : fs::directory_iterator(dir.empty() ? fs::path(".") : dir)) {
    const std::string name = entry.path().filename().string();
    if (entry.path().extension() == ".safetensors" && shard_names.count(name) == 0) {
      store.notes_.push_back("shard-like file " + name + " is not referenced by the index and was ignored");
    }
  }
  return store;
}

TensorStore TensorStore::open_directory(const std::string& dir) {
  const fs::path index = fs::path(dir) / "model.safetensors.index.json";
  if (fs::exists(index)) return open_index(index.string());
  const fs::path single = fs::path(dir) / "model.safetensors";
  if (fs::exists(single)) return open_file(single.string());
  throw InputError(dir + ": neither model.safetensors nor model.safetensors.index.json is present");
}

void TensorStore::rename(const std::function<std::string(const std::string&)>& new_name) {
  std::map<std::string, TensorRef> renamed;
  for (const auto& [name, ref] : tensors_) {
    const std::string to = new_name(name);
    if (to.empty()) continue;
    const auto [at, inserted] = renamed.emplace(to, ref);
    if (!inserted) throw InputError("tensors '" + at->second.name() + "' and '" + name + "' both map to '" + to + "'");
  }
  tensors_ = std::move(renamed);
}

const TensorRef* TensorStore::find(const std::string& name) const {
  const auto it = tensors_.find(name);
  return it == tensors_.end() ? nullptr : &it->second;
}

uint64_t TensorStore::bytes_on_disk() const {
  uint64_t total = 0;
  for (const auto& f : sources_) total += f->mapping().bytes().size();
  return total;
}

TensorStore open_checkpoint_file(const std::string& path) {
  const std::string suffix = fs::path(path).extension().string();
  if (suffix == ".safetensors") return TensorStore::open_file(path);
  if (suffix == ".pt" || suffix == ".pth") return TensorStore::open_torch_archive(path);
  throw InputError(path + ": unknown checkpoint suffix '" + suffix + "' (expected .safetensors, .pt or .pth)");
}

}  // namespace loopvla
