#include "runtime/io/safetensors.h"

#include <algorithm>
#include <cstring>
#include <set>

#include <nlohmann/json.hpp>

#include "runtime/io/utf8.h"
#include "runtime/error.h"
#include "runtime/host_tensor.h"

namespace loopvla {
namespace {

using json = nlohmann::json;

[[noreturn]] void fail(const std::string& label, const std::string& what) {
  throw InputError(label + ": " + what);
}

[[noreturn]] void fail_tensor(const std::string& label, const std::string& tensor, const std::string& what) {
  throw InputError(label + ": tensor '" + tensor + "': " + what);
}

// Multiplies with an overflow check; false when the product does not fit in 64 bits.
bool checked_multiply(uint64_t a, uint64_t b, uint64_t* out) { return !__builtin_mul_overflow(a, b, out); }

// nlohmann keeps the last of duplicate keys silently; the reference rejects them, so track the keys
// of every open object. Depth is bounded because a valid header nests at most three levels.
json parse_header_json(std::string_view text, const std::string& label) {
  std::vector<std::set<std::string>> open_objects;
  std::string duplicate;
  int too_deep = 0;
  auto callback = [&](int depth, json::parse_event_t event, json& parsed) {
    if (depth > 3) too_deep = depth;
    switch (event) {
      case json::parse_event_t::object_start: open_objects.emplace_back(); break;
      case json::parse_event_t::object_end: open_objects.pop_back(); break;
      case json::parse_event_t::key: {
        const auto& key = parsed.get_ref<const std::string&>();
        if (!open_objects.back().insert(key).second && duplicate.empty()) duplicate = key;
        break;
      }
      default: break;
    }
    return too_deep == 0;
  };
  json parsed;
  try {
    parsed = json::parse(text.begin(), text.end(), callback);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for numbers like 4e44444
    if (too_deep != 0) fail(label, "header JSON nests deeper than a safetensors header can (depth " + std::to_string(too_deep) + ")");
    fail(label, std::string("header is not valid JSON: ") + e.what());
  }
  if (too_deep != 0) fail(label, "header JSON nests deeper than a safetensors header can (depth " + std::to_string(too_deep) + ")");
  if (!duplicate.empty()) fail(label, "header has the key '" + duplicate + "' twice");
  return parsed;
}

std::map<std::string, std::string> parse_metadata(const json& value, const std::string& label) {
  if (!value.is_object()) fail(label, "__metadata__ must be an object of strings");
  std::map<std::string, std::string> metadata;
  for (const auto& [key, entry] : value.items()) {
    if (!entry.is_string()) fail(label, "__metadata__ value for '" + key + "' is not a string");
    metadata[key] = entry.get<std::string>();
  }
  return metadata;
}

uint64_t read_unsigned(const json& value, const std::string& label, const std::string& tensor, const char* field) {
  if (!value.is_number_unsigned()) fail_tensor(label, tensor, std::string(field) + " must hold non-negative integers");
  return value.get<uint64_t>();
}

TensorInfo parse_tensor_entry(const std::string& name, const json& entry, const std::string& label) {
  if (!entry.is_object()) fail_tensor(label, name, "entry is not an object");
  TensorInfo t;
  t.name = name;

  const auto dtype_it = entry.find("dtype");
  if (dtype_it == entry.end() || !dtype_it->is_string()) fail_tensor(label, name, "missing string field 'dtype'");
  const auto dtype = parse_dtype(dtype_it->get<std::string>());
  if (!dtype) fail_tensor(label, name, "unknown dtype '" + dtype_it->get<std::string>() + "'");
  t.dtype = *dtype;

  const auto shape_it = entry.find("shape");
  if (shape_it == entry.end() || !shape_it->is_array()) fail_tensor(label, name, "missing array field 'shape'");
  uint64_t elements = 1;
  for (const auto& dim : *shape_it) {
    const uint64_t d = read_unsigned(dim, label, name, "shape");
    if (d > static_cast<uint64_t>(INT64_MAX) || !checked_multiply(elements, d, &elements)) {
      fail_tensor(label, name, "shape's element count overflows 64 bits");
    }
    t.shape.push_back(static_cast<int64_t>(d));
  }

  const auto offsets_it = entry.find("data_offsets");
  if (offsets_it == entry.end() || !offsets_it->is_array() || offsets_it->size() != 2) {
    fail_tensor(label, name, "missing field 'data_offsets' = [begin, end]");
  }
  t.begin = read_unsigned((*offsets_it)[0], label, name, "data_offsets");
  t.end = read_unsigned((*offsets_it)[1], label, name, "data_offsets");
  if (t.end < t.begin) fail_tensor(label, name, "data_offsets end " + std::to_string(t.end) + " is before begin " + std::to_string(t.begin));

  uint64_t bytes = 0;
  if (!checked_multiply(elements, dtype_size(t.dtype), &bytes)) fail_tensor(label, name, "byte size overflows 64 bits");
  if (bytes != t.byte_size()) {
    fail_tensor(label, name, "shape and dtype need " + std::to_string(bytes) + " bytes but data_offsets span " +
                                 std::to_string(t.byte_size()));
  }
  return t;
}

// Offsets must tile the data buffer exactly: sorted, starting at 0, no gap, no overlap, ending at
// the end of the file.
void check_offsets_tile_buffer(const std::vector<TensorInfo>& sorted, uint64_t buffer_size, const std::string& label) {
  uint64_t expected_begin = 0;
  for (const auto& t : sorted) {
    if (t.begin != expected_begin) {
      fail_tensor(label, t.name, "data_offsets begin " + std::to_string(t.begin) + " should be " +
                                     std::to_string(expected_begin) + (t.begin > expected_begin ? " (gap)" : " (overlap)"));
    }
    expected_begin = t.end;
  }
  if (expected_begin != buffer_size) {
    fail(label, "tensor data ends at byte " + std::to_string(expected_begin) + " of a " + std::to_string(buffer_size) +
                    "-byte data buffer (file size must be 8 + header + data exactly)");
  }
}

}  // namespace

int64_t TensorInfo::element_count() const { return loopvla::element_count(shape); }

const TensorInfo* SafetensorsHeader::find(const std::string& name) const {
  const auto it = index.find(name);
  return it == index.end() ? nullptr : &tensors[it->second];
}

SafetensorsHeader parse_safetensors(std::span<const std::byte> file, const std::string& label) {
  if (file.size() < 8) fail(label, "file is " + std::to_string(file.size()) + " bytes, too short for the 8-byte header length");
  uint64_t header_size = 0;
  for (int i = 7; i >= 0; --i) header_size = (header_size << 8) | static_cast<uint8_t>(file[static_cast<size_t>(i)]);
  if (header_size > kMaxSafetensorsHeader) {
    fail(label, "header length " + std::to_string(header_size) + " exceeds the limit of " + std::to_string(kMaxSafetensorsHeader));
  }
  if (header_size > file.size() - 8) {
    fail(label, "header length " + std::to_string(header_size) + " runs past the end of the " + std::to_string(file.size()) + "-byte file");
  }
  const std::string_view text(reinterpret_cast<const char*>(file.data() + 8), header_size);
  if (const auto bad = first_invalid_utf8(text)) fail(label, "header is not valid UTF-8 (byte " + std::to_string(*bad) + ")");

  const json root = parse_header_json(text, label);
  if (!root.is_object()) fail(label, "header JSON is not an object");

  SafetensorsHeader header;
  header.data_start = 8 + header_size;
  for (const auto& [key, value] : root.items()) {
    if (key == "__metadata__") {
      header.metadata = parse_metadata(value, label);
    } else {
      header.tensors.push_back(parse_tensor_entry(key, value, label));
    }
  }
  std::stable_sort(header.tensors.begin(), header.tensors.end(), [](const TensorInfo& a, const TensorInfo& b) {
    return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
  });
  check_offsets_tile_buffer(header.tensors, file.size() - header.data_start, label);
  for (size_t i = 0; i < header.tensors.size(); ++i) header.index.emplace(header.tensors[i].name, i);
  return header;
}

SafetensorsFile::SafetensorsFile(const std::string& path)
    : map_(std::make_unique<MappedFile>(path)), header_(parse_safetensors(map_->bytes(), path)) {}

std::span<const std::byte> SafetensorsFile::data(const TensorInfo& t) const {
  return map_->bytes().subspan(header_.data_start + t.begin, t.byte_size());
}

}  // namespace loopvla
