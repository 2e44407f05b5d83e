#include "importer/torch_archive.h"

#include <map>

#include "importer/torch_pickle.h"
#include "importer/zip_archive.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

[[noreturn]] void fail(const std::string& label, const std::string& what) { throw InputError(label + ": " + what); }

// torch.load takes the folder from the first entry and requires every record to be in it.
std::string archive_prefix(const ZipDirectory& dir, const std::string& label) {
  if (dir.entries.empty()) fail(label, "the zip archive holds no records");
  const std::string& first = dir.entries.front().name;
  const size_t slash = first.find('/');
  if (slash == std::string::npos) fail(label, "zip entry '" + first + "' is not inside a folder, as every PyTorch record is");
  const std::string prefix = first.substr(0, slash);
  for (const auto& e : dir.entries) {
    if (e.name.compare(0, prefix.size() + 1, prefix + "/") != 0) {
      fail(label, "zip entry '" + e.name + "' is outside the archive folder '" + prefix + "/'");
    }
  }
  return prefix;
}

// The bytes of a small record read for its content, CRC-checked; nullptr-like empty optional
// when absent.
std::optional<std::string_view> small_record(std::span<const std::byte> file, const ZipDirectory& dir, const std::string& name,
                                             const std::string& label) {
  const ZipEntry* e = dir.find(name);
  if (e == nullptr) return std::nullopt;
  const auto bytes = zip_entry_bytes(file, *e);
  if (crc32(bytes) != e->crc32) fail(label, "record '" + name + "' fails its CRC check (the file is damaged)");
  return std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size());
}

void check_not_torchscript(const ZipDirectory& dir, const std::string& prefix, const std::string& label) {
  const std::string code = prefix + "/code/";
  for (const auto& e : dir.entries) {
    if (e.name == prefix + "/constants.pkl" || e.name.compare(0, code.size(), code) == 0) {
      fail(label, "a TorchScript archive (torch.jit.save), not a torch.save state dict");
    }
  }
}

void check_version_and_byteorder(std::span<const std::byte> file, const ZipDirectory& dir, const std::string& prefix,
                                 const std::string& label) {
  auto version = small_record(file, dir, prefix + "/version", label);
  if (!version) version = small_record(file, dir, prefix + "/.data/version", label);
  if (!version) fail(label, "no '" + prefix + "/version' record: not an archive torch.save wrote");
  std::string_view digits = *version;
  if (!digits.empty() && digits.back() == '\n') digits.remove_suffix(1);
  if (digits.empty() || digits.size() > 9 || digits.find_first_not_of("0123456789") != std::string_view::npos) {
    fail(label, "record '" + prefix + "/version' is not a version number");
  }
  if (const auto order = small_record(file, dir, prefix + "/byteorder", label); order && *order != "little") {
    fail(label, "record '" + prefix + "/byteorder' says '" + std::string(order->substr(0, 16)) +
                    "': only little-endian checkpoints are read");
  }
}

struct StorageUse {
  const PickledStorage* first;  // the first tensor's persistent id for this key
  const ZipEntry* record;
};

// Resolves the storage record of `t` and checks that it holds exactly what the persistent id
// declares, the same for every tensor that shares it.
const ZipEntry* storage_record(const PickledTensor& t, const ZipDirectory& dir, const std::string& prefix,
                               std::map<std::string, StorageUse>& seen, const std::string& label) {
  const PickledStorage& s = t.storage;
  const auto fail_tensor = [&](const std::string& what) { fail(label, "tensor '" + t.name + "': " + what); };
  if (s.key.empty() || s.key.find('/') != std::string::npos) fail_tensor("storage key '" + s.key + "' is not a record name");
  if (const auto it = seen.find(s.key); it != seen.end()) {
    if (it->second.first->type_name != s.type_name || it->second.first->numel != s.numel) {
      fail_tensor("storage '" + s.key + "' is declared as " + s.type_name + " of " + std::to_string(s.numel) +
                  " elements here but as " + it->second.first->type_name + " of " + std::to_string(it->second.first->numel) +
                  " by an earlier tensor");
    }
    return it->second.record;
  }
  const std::string name = prefix + "/data/" + s.key;
  const ZipEntry* record = dir.find(name);
  if (record == nullptr) fail_tensor("its storage record '" + name + "' is missing");
  uint64_t bytes = 0;
  if (__builtin_mul_overflow(s.numel, dtype_size(*s.dtype), &bytes) || bytes != record->size) {
    fail_tensor("storage record '" + name + "' holds " + std::to_string(record->size) + " bytes but its persistent id declares " +
                std::to_string(s.numel) + " " + std::string(dtype_name(*s.dtype)) + " elements");
  }
  seen.emplace(s.key, StorageUse{&s, record});
  return record;
}

TensorInfo tensor_info(const PickledTensor& t, const ZipEntry& record, const std::string& label) {
  const size_t elem = dtype_size(*t.storage.dtype);
  TensorInfo info;
  info.name = t.name;
  info.dtype = *t.storage.dtype;
  info.shape = t.shape;
  // check_view bounded offset + count by the storage's numel, whose byte size is the record's.
  info.begin = record.data_offset + t.storage_offset * elem;
  info.end = info.begin + static_cast<uint64_t>(info.element_count()) * elem;
  if (info.begin % elem != 0) {
    fail(label, "tensor '" + t.name + "' starts at byte " + std::to_string(info.begin) + ", not aligned to its " +
                    std::to_string(elem) + "-byte elements (PyTorch aligns records to 64 bytes)");
  }
  return info;
}

}  // namespace

TorchArchiveContents parse_torch_archive(std::span<const std::byte> file, const std::string& label) {
  const ZipDirectory dir = parse_zip(file, label);
  TorchArchiveContents out;
  out.prefix = archive_prefix(dir, label);
  check_not_torchscript(dir, out.prefix, label);
  check_version_and_byteorder(file, dir, out.prefix, label);
  const std::string pickle_name = out.prefix + "/data.pkl";
  const auto pickle = small_record(file, dir, pickle_name, label);
  if (!pickle) fail(label, "no '" + pickle_name + "' record: not an archive torch.save wrote");
  const TorchStateDict state = parse_torch_pickle(std::as_bytes(std::span(pickle->data(), pickle->size())), label + ": " + pickle_name);
  out.wrapper_key = state.wrapper_key;
  std::map<std::string, StorageUse> seen;
  for (const PickledTensor& t : state.tensors) {
    const ZipEntry* record = storage_record(t, dir, out.prefix, seen, label);
    out.tensors.push_back(tensor_info(t, *record, label));
  }
  return out;
}

TorchArchive::TorchArchive(const std::string& path)
    : map_(std::make_unique<MappedFile>(path)), contents_(parse_torch_archive(map_->bytes(), path)) {}

}  // namespace loopvla
