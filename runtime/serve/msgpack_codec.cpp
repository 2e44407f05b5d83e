#include "runtime/serve/msgpack_codec.h"

#include <bit>
#include <limits>

#include "runtime/error.h"

namespace loopvla::serve {

static_assert(std::endian::native == std::endian::little,
              "ndarrays are read and written in place as little-endian");

std::optional<std::string_view> as_bytes(const msgpack::object& object) {
  if (object.type == msgpack::type::STR) return std::string_view(object.via.str.ptr, object.via.str.size);
  if (object.type == msgpack::type::BIN) return std::string_view(object.via.bin.ptr, object.via.bin.size);
  return std::nullopt;
}

const msgpack::object* find_key(const msgpack::object& map, std::string_view name) {
  if (map.type != msgpack::type::MAP) return nullptr;
  for (std::uint32_t i = 0; i < map.via.map.size; ++i) {
    const msgpack::object_kv& entry = map.via.map.ptr[i];
    std::optional<std::string_view> key = as_bytes(entry.key);
    if (key && *key == name) return &entry.val;
  }
  return nullptr;
}

std::string_view type_name(const msgpack::object& object) {
  switch (object.type) {
    case msgpack::type::NIL: return "nil";
    case msgpack::type::BOOLEAN: return "boolean";
    case msgpack::type::POSITIVE_INTEGER: return "positive integer";
    case msgpack::type::NEGATIVE_INTEGER: return "negative integer";
    case msgpack::type::FLOAT32: return "float32";
    case msgpack::type::FLOAT64: return "float64";
    case msgpack::type::STR: return "str";
    case msgpack::type::BIN: return "bin";
    case msgpack::type::ARRAY: return "array";
    case msgpack::type::MAP: return is_ndarray(object) ? "ndarray" : "map";
    case msgpack::type::EXT: return "ext";
  }
  return "unknown";
}

std::optional<int> dtype_itemsize(std::string_view dtype) {
  bool big_endian = false;
  if (!dtype.empty() && (dtype[0] == '<' || dtype[0] == '>' || dtype[0] == '|' || dtype[0] == '=')) {
    big_endian = dtype[0] == '>';
    dtype.remove_prefix(1);
  }
  if (dtype.size() < 2 || std::string_view("biuf").find(dtype[0]) == std::string_view::npos) return std::nullopt;
  int size = 0;
  for (char digit : dtype.substr(1)) {
    if (digit < '0' || digit > '9' || size > 64) return std::nullopt;
    size = size * 10 + (digit - '0');
  }
  if (size != 1 && size != 2 && size != 4 && size != 8) return std::nullopt;
  if (big_endian && size > 1) return std::nullopt;
  return size;
}

bool is_uint8_dtype(std::string_view dtype) {
  if (!dtype.empty() && (dtype[0] == '<' || dtype[0] == '>' || dtype[0] == '|' || dtype[0] == '=')) {
    dtype.remove_prefix(1);
  }
  return dtype == "u1";
}

bool is_ndarray(const msgpack::object& object) { return find_key(object, "__ndarray__") != nullptr; }

namespace {

const msgpack::object& required_field(const msgpack::object& map, std::string_view name) {
  const msgpack::object* value = find_key(map, name);
  if (value == nullptr) throw InputError("ndarray has no '" + std::string(name) + "'");
  return *value;
}

// Reads `shape` into the view; returns the element count (checked against overflow).
std::uint64_t read_shape(const msgpack::object& shape, NdArrayView& view) {
  if (shape.type != msgpack::type::ARRAY) {
    throw InputError("ndarray shape is a " + std::string(type_name(shape)) + ", not a list of integers");
  }
  if (shape.via.array.size > kMaxNdArrayRank) {
    throw InputError("ndarray shape has " + std::to_string(shape.via.array.size) + " dimensions, at most " +
                     std::to_string(kMaxNdArrayRank) + " are read");
  }
  std::uint64_t count = 1;
  bool overflow = false;
  for (std::uint32_t d = 0; d < shape.via.array.size; ++d) {
    const msgpack::object& extent = shape.via.array.ptr[d];
    if (extent.type != msgpack::type::POSITIVE_INTEGER) {
      throw InputError("ndarray shape[" + std::to_string(d) + "] is a " + std::string(type_name(extent)) +
                       ", not a non-negative integer");
    }
    std::uint64_t value = extent.via.u64;
    if (value > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) overflow = true;
    if (value != 0 && count > std::numeric_limits<std::uint64_t>::max() / value) overflow = true;
    count = overflow ? 0 : count * value;
    view.shape[d] = static_cast<std::int64_t>(value);
  }
  view.rank = static_cast<int>(shape.via.array.size);
  if (overflow) throw InputError("ndarray shape's element count overflows");
  return count;
}

std::string shape_text(const NdArrayView& view) {
  std::string text = "[";
  for (int d = 0; d < view.rank; ++d) text += (d ? "," : "") + std::to_string(view.shape[d]);
  return text + "]";
}

}  // namespace

NdArrayView read_ndarray(const msgpack::object& object) {
  NdArrayView view;
  std::optional<std::string_view> dtype = as_bytes(required_field(object, "dtype"));
  if (!dtype) throw InputError("ndarray dtype is not a string");
  view.dtype = *dtype;
  std::optional<int> itemsize = dtype_itemsize(view.dtype);
  if (!itemsize) throw InputError("ndarray dtype '" + std::string(view.dtype) + "' is not a supported numpy dtype");
  std::uint64_t count = read_shape(required_field(object, "shape"), view);
  std::optional<std::string_view> data = as_bytes(required_field(object, "data"));
  if (!data) throw InputError("ndarray data is not bytes");
  // count * itemsize cannot overflow silently: a count this large already exceeds any message.
  bool fits = count <= std::numeric_limits<std::uint64_t>::max() / static_cast<std::uint64_t>(*itemsize);
  if (!fits || count * static_cast<std::uint64_t>(*itemsize) != data->size()) {
    throw InputError("ndarray data has " + std::to_string(data->size()) + " bytes, but dtype '" +
                     std::string(view.dtype) + "' and shape " + shape_text(view) + " need " +
                     (fits ? std::to_string(count * static_cast<std::uint64_t>(*itemsize)) : "more"));
  }
  view.data = {reinterpret_cast<const std::uint8_t*>(data->data()), data->size()};
  return view;
}

void pack_str(Packer& packer, std::string_view text) {
  packer.pack_str(static_cast<std::uint32_t>(text.size()));
  packer.pack_str_body(text.data(), static_cast<std::uint32_t>(text.size()));
}

namespace {
void pack_bin_key(Packer& packer, std::string_view key) {
  packer.pack_bin(static_cast<std::uint32_t>(key.size()));
  packer.pack_bin_body(key.data(), static_cast<std::uint32_t>(key.size()));
}
}  // namespace

void pack_ndarray(Packer& packer, std::string_view dtype, std::span<const std::int64_t> shape,
                  std::span<const std::uint8_t> data) {
  packer.pack_map(4);
  pack_bin_key(packer, "__ndarray__");
  packer.pack_true();
  pack_bin_key(packer, "data");
  packer.pack_bin(static_cast<std::uint32_t>(data.size()));
  packer.pack_bin_body(reinterpret_cast<const char*>(data.data()), static_cast<std::uint32_t>(data.size()));
  pack_bin_key(packer, "dtype");
  pack_str(packer, dtype);
  pack_bin_key(packer, "shape");
  packer.pack_array(static_cast<std::uint32_t>(shape.size()));
  for (std::int64_t extent : shape) packer.pack_int64(extent);
}

void pack_json(Packer& packer, const nlohmann::json& value) {
  using Type = nlohmann::json::value_t;
  switch (value.type()) {
    case Type::null:
    case Type::discarded: packer.pack_nil(); return;
    case Type::boolean: value.get<bool>() ? packer.pack_true() : packer.pack_false(); return;
    case Type::number_integer: packer.pack_int64(value.get<std::int64_t>()); return;
    case Type::number_unsigned: packer.pack_uint64(value.get<std::uint64_t>()); return;
    case Type::number_float: packer.pack_double(value.get<double>()); return;
    case Type::string: pack_str(packer, value.get_ref<const std::string&>()); return;
    case Type::binary: {
      const auto& bytes = value.get_binary();
      packer.pack_bin(static_cast<std::uint32_t>(bytes.size()));
      packer.pack_bin_body(reinterpret_cast<const char*>(bytes.data()), static_cast<std::uint32_t>(bytes.size()));
      return;
    }
    case Type::array:
      packer.pack_array(static_cast<std::uint32_t>(value.size()));
      for (const nlohmann::json& element : value) pack_json(packer, element);
      return;
    case Type::object:
      packer.pack_map(static_cast<std::uint32_t>(value.size()));
      for (const auto& [key, element] : value.items()) {
        pack_str(packer, key);
        pack_json(packer, element);
      }
      return;
  }
}

}  // namespace loopvla::serve
