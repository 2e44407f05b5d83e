#include "runtime/io/safetensors_writer.h"

#include <algorithm>
#include <exception>
#include <stdexcept>
#include <thread>

#include <nlohmann/json.hpp>

#include "runtime/io/atomic_file.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"
#include "runtime/mapped_file.h"

namespace loopvla {
namespace {

uint64_t byte_size_of(const TensorToWrite& t) { return static_cast<uint64_t>(element_count(t.shape)) * dtype_size(t.dtype); }

// Runs a producer into its reserved range [at, at + expected): small chunks gathered in `buffer`
// (reused across tensors, so its pages are faulted in once), large ones written directly.
void produce_at(const AtomicFile& out, uint64_t at, const TensorToWrite& t, uint64_t expected, std::vector<std::byte>& buffer) {
  constexpr size_t kGather = size_t{1} << 20;
  uint64_t emitted = 0;
  auto write = [&](std::span<const std::byte> bytes) {
    if (emitted + bytes.size() > expected) throw std::logic_error("write_safetensors: producer of '" + t.name + "' emitted too many bytes");
    out.write_at(at + emitted, bytes);
    emitted += bytes.size();
  };
  auto flush = [&] {
    write(buffer);
    buffer.clear();
  };
  buffer.clear();
  t.produce([&](std::span<const std::byte> chunk) {
    if (buffer.size() + chunk.size() > kGather) flush();
    if (chunk.size() >= kGather) return write(chunk);
    buffer.insert(buffer.end(), chunk.begin(), chunk.end());
  });
  flush();
  if (emitted != expected) throw std::logic_error("write_safetensors: producer of '" + t.name + "' emitted the wrong byte count");
}

}  // namespace

TensorToWrite tensor_from_bytes(std::string name, DType dtype, std::vector<int64_t> shape,
                                std::span<const std::byte> bytes) {
  return TensorToWrite{std::move(name), dtype, std::move(shape), [bytes](const ByteSink& sink) { sink(bytes); }};
}

TensorToWrite tensor_from_file(std::string name, DType dtype, std::vector<int64_t> shape, const MappedFile& file,
                               std::span<const std::byte> bytes) {
  TensorToWrite t = tensor_from_bytes(std::move(name), dtype, std::move(shape), bytes);
  t.source_file = &file;
  t.source_offset = static_cast<uint64_t>(bytes.data() - file.bytes().data());
  return t;
}

std::string safetensors_header_text(const std::vector<TensorToWrite>& sorted,
                                    const std::map<std::string, std::string>& metadata) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  uint64_t offset = 0;
  for (const auto& t : sorted) {
    const uint64_t end = offset + byte_size_of(t);
    header[t.name] = {{"dtype", dtype_name(t.dtype)}, {"shape", t.shape}, {"data_offsets", {offset, end}}};
    offset = end;
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  return text;
}

void write_safetensors(const std::string& path, std::vector<TensorToWrite> tensors,
                       const std::map<std::string, std::string>& metadata) {
  std::sort(tensors.begin(), tensors.end(), [](const auto& a, const auto& b) { return a.name < b.name; });
  for (size_t i = 1; i < tensors.size(); ++i) {
    if (tensors[i].name == tensors[i - 1].name) throw InputError(path + ": tensor '" + tensors[i].name + "' written twice");
  }
  const std::string header = safetensors_header_text(tensors, metadata);
  AtomicFile out(path);
  std::byte length[8];
  for (int i = 0; i < 8; ++i) length[i] = static_cast<std::byte>((header.size() >> (8 * i)) & 0xff);
  out.write(std::span<const std::byte>(length, 8));
  out.write(header);
  std::vector<uint64_t> at(tensors.size());
  for (size_t i = 0; i < tensors.size(); ++i) at[i] = out.reserve(byte_size_of(tensors[i]));
  // Two lanes over disjoint ranges: file ranges are copied by the kernel on this thread while the
  // producers (seeded initializations, converted values) compute on another, so on two cores
  // generating hundreds of MB of values hides behind the copy.
  auto produce_all = [&] {
    std::vector<std::byte> buffer;
    for (size_t i = 0; i < tensors.size(); ++i) {
      if (tensors[i].source_file == nullptr) produce_at(out, at[i], tensors[i], byte_size_of(tensors[i]), buffer);
    }
  };
  std::exception_ptr producer_error;
  {
    std::jthread producers([&] {
      try {
        produce_all();
      } catch (...) {
        producer_error = std::current_exception();
      }
    });
    for (size_t i = 0; i < tensors.size(); ++i) {
      const TensorToWrite& t = tensors[i];
      if (t.source_file != nullptr) out.copy_at(at[i], *t.source_file, t.source_offset, byte_size_of(t));
    }
  }  // joins the producers, also when a copy throws
  if (producer_error) std::rethrow_exception(producer_error);
  out.commit();
}

}  // namespace loopvla
