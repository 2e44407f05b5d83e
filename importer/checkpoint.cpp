#include "importer/checkpoint.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "runtime/error.h"

namespace loopvla {
namespace {

std::string shape_text(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

void check_weight(const TensorRef& ref, const TensorSpec& spec) {
  const TensorInfo& info = *ref.info;
  if (info.shape != spec.shape) {
    throw InputError(ref.file->path() + ": tensor '" + spec.hf_name + "' has shape " + shape_text(info.shape) +
                     " but the config implies " + shape_text(spec.shape));
  }
  if (!is_float_dtype(info.dtype)) {
    throw InputError(ref.file->path() + ": tensor '" + spec.hf_name + "' has dtype " + std::string(dtype_name(info.dtype)) +
                     "; weights must be floating point");
  }
}

// Tied checkpoints may still store lm_head; it is accepted only if it equals the embedding.
bool tensors_equal(const TensorRef& a, const TensorRef& b) {
  if (a.info->shape != b.info->shape) return false;
  if (a.info->dtype == b.info->dtype) return std::ranges::equal(a.bytes(), b.bytes());
  const size_t n = static_cast<size_t>(a.info->element_count());
  std::vector<float> fa(n), fb(n);
  convert_to_f32(a.info->dtype, a.bytes().data(), fa.data(), n);
  convert_to_f32(b.info->dtype, b.bytes().data(), fb.data(), n);
  return fa == fb;
}

}  // namespace

const TensorRef& DecoderCheckpoint::weight(const std::string& canonical) const {
  const auto it = weights.find(canonical);
  if (it == weights.end()) throw InputError(directory + ": no weight '" + canonical + "'");
  return it->second;
}

DecoderCheckpoint open_hf_checkpoint(const std::string& directory) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(directory)) throw InputError(directory + ": not a directory");
  return checkpoint_from_store(directory, read_hf_config((fs::path(directory) / "config.json").string()), TensorStore::open_directory(directory));
}

DecoderCheckpoint checkpoint_from_store(const std::string& directory, ModelConfig model_config, TensorStore store) {
  DecoderCheckpoint ckpt{directory, std::move(model_config), std::move(store), {}, {}, {}, false, {}};
  const DecoderConfig& config = ckpt.config.decoder;
  ckpt.table = decoder_tensor_table(config);
  ckpt.notes = ckpt.store.notes();

  std::set<std::string> expected;
  for (const TensorSpec& spec : ckpt.table) {
    expected.insert(spec.hf_name);
    const TensorRef* ref = ckpt.store.find(spec.hf_name);
    if (ref == nullptr) {
      if (spec.required) throw InputError(directory + ": missing tensor '" + spec.hf_name + "' (expected shape " + shape_text(spec.shape) + ")");
      continue;
    }
    check_weight(*ref, spec);
    if (spec.group == TensorGroup::kLmHead) ckpt.lm_head_stored = true;
    if (spec.group == TensorGroup::kLmHead && config.tie_word_embeddings) continue;
    ckpt.weights.emplace(spec.name, *ref);
  }
  if (config.tie_word_embeddings && ckpt.lm_head_stored) {
    const TensorRef& embed = ckpt.weights.at("model.embed_tokens.weight");
    if (!tensors_equal(*ckpt.store.find(hf_tensor_name(config.architecture, "lm_head.weight")), embed)) {
      throw InputError(directory + ": tie_word_embeddings is true but the stored lm_head.weight differs from the embedding");
    }
    ckpt.notes.push_back("lm_head.weight is stored and identical to the tied embedding; the embedding is used");
  }
  for (const auto& [name, ref] : ckpt.store.tensors()) {
    if (expected.count(name) != 0) continue;
    if (is_vision_tensor(config.architecture, name)) {
      ckpt.vision_tensors.push_back(name);
    } else if (is_ignorable_leftover(name)) {
      ckpt.notes.push_back("ignored stale buffer '" + name + "'");
    } else {
      throw InputError(ref.file->path() + ": unexpected tensor '" + name + "' for " + architecture_name(config.architecture));
    }
  }
  return ckpt;
}

void check_tensor_values(const TensorStore& store) {
  // Work items are slices of at most 64 MiB so one large embedding does not serialize the scan.
  // Slices are read with pread rather than through the mapping (see MappedFile::stream).
  struct Slice {
    const TensorRef* ref;
    size_t first_element;
    size_t element_count;
  };
  constexpr size_t kSliceBytes = size_t{64} << 20;
  std::vector<Slice> slices;
  for (const auto& [name, ref] : store.tensors()) {
    if (!is_float_dtype(ref.info->dtype)) continue;
    const size_t elem = dtype_size(ref.info->dtype);
    const size_t total = static_cast<size_t>(ref.info->element_count());
    const size_t per_slice = kSliceBytes / elem;
    for (size_t first = 0; first < total; first += per_slice) slices.push_back({&ref, first, std::min(per_slice, total - first)});
  }
  std::atomic<size_t> next{0};
  // The lowest slice with a bad value wins, so the message does not depend on thread timing.
  std::mutex found_mutex;
  size_t found_slice = SIZE_MAX;
  std::string found;
  auto worker = [&] {
    std::vector<std::byte> buffer(size_t{1} << 20);  // a multiple of every element size
    for (size_t i = next++; i < slices.size(); i = next++) {
      const Slice& s = slices[i];
      const DType dtype = s.ref->info->dtype;
      const size_t elem = dtype_size(dtype);
      const uint64_t offset = s.ref->file->data_start() + s.ref->info->begin + s.first_element * elem;
      size_t chunk_first = s.first_element;
      std::optional<size_t> bad;
      s.ref->file->mapping().stream(offset, s.element_count * elem, buffer, [&](std::span<const std::byte> chunk) {
        if (!bad) {
          if (const auto at = find_non_finite(dtype, chunk)) bad = chunk_first + *at;
        }
        chunk_first += chunk.size() / elem;
      });
      if (bad) {
        std::lock_guard lock(found_mutex);
        if (i < found_slice) {
          found_slice = i;
          found = s.ref->file->path() + ": tensor '" + s.ref->name() + "' holds a NaN or infinity at element " + std::to_string(*bad);
        }
      }
    }
  };
  const unsigned threads = std::max(1u, std::min(4u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  if (!found.empty()) throw InputError(found);
}

}  // namespace loopvla
