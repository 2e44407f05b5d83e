// msgpack helpers for the policy server: map lookups that accept str and bin keys alike,
// msgpack-numpy ndarrays read without copying (validated field by field) and written the way the
// clients' msgpack_numpy.pack_array writes them, and JSON metadata as msgpack.
//
// The wire form of an ndarray (openpi's / StarVLA's msgpack_numpy.py) is a map
//   {b"__ndarray__": True, b"data": <bin>, b"dtype": "<f4" (numpy dtype.str), b"shape": [d0, ...]}
// whose keys Python packs as bin (they are bytes objects); a client's own keys ("examples",
// "image") are str. Readers here accept either, as msgpack_numpy itself does.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include <msgpack.hpp>
#include <nlohmann/json.hpp>

namespace loopvla::serve {

// The bytes of a str or bin object; nullopt for any other type.
std::optional<std::string_view> as_bytes(const msgpack::object& object);
// The value under key `name` (a str or bin key) of a map, or nullptr; nullptr when not a map.
const msgpack::object* find_key(const msgpack::object& map, std::string_view name);
// A readable name of an object's msgpack type, for error messages ("map", "array", "str", ...).
std::string_view type_name(const msgpack::object& object);

// Bytes per element of a numpy dtype string of the form [<>|=]?[biuf]N (what dtype.str writes),
// or nullopt for anything else. Multi-byte big-endian ('>') is refused too: we read in place.
std::optional<int> dtype_itemsize(std::string_view dtype);
// True for the one-byte unsigned integer dtype in any of its spellings ("|u1", "u1", "<u1", ...).
bool is_uint8_dtype(std::string_view dtype);

constexpr int kMaxNdArrayRank = 8;

// An ndarray as it sits in the message: nothing copied, valid while the message's buffer is.
struct NdArrayView {
  std::string_view dtype;
  std::array<std::int64_t, kMaxNdArrayRank> shape{};
  int rank = 0;
  std::span<const std::uint8_t> data;
};

// True when `object` is a map with an `__ndarray__` key (msgpack_numpy tests presence only).
bool is_ndarray(const msgpack::object& object);
// Reads an ndarray map, checking that dtype is a known dtype string, shape a list of at most
// kMaxNdArrayRank non-negative integers, and data bin (or str) of exactly prod(shape) * itemsize
// bytes. Throws InputError saying which field is wrong (without a path: callers prefix theirs).
NdArrayView read_ndarray(const msgpack::object& object);

using Packer = msgpack::packer<msgpack::sbuffer>;

void pack_str(Packer& packer, std::string_view text);
// An ndarray map exactly as msgpack_numpy.pack_array writes it (bin keys), so the Python
// client's unpack_array turns it back into a numpy array.
void pack_ndarray(Packer& packer, std::string_view dtype, std::span<const std::int64_t> shape,
                  std::span<const std::uint8_t> data);
// A JSON value as msgpack (objects as maps with str keys, arrays, strings, numbers, booleans,
// null, binary as bin).
void pack_json(Packer& packer, const nlohmann::json& value);

}  // namespace loopvla::serve
