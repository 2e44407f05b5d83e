#include "runtime/serve/message_router.h"

#include <chrono>
#include <stdexcept>

#include "runtime/error.h"
#include "runtime/serve/msgpack_codec.h"

namespace loopvla::serve {
namespace {

// Every str and bin object points into the message instead of being copied into the zone:
// images are read in place.
bool reference_in_place(msgpack::type::object_type, std::size_t, void*) { return true; }

constexpr std::size_t kZoneChunkBytes = 64 * 1024;  // a request's object tree fits in one chunk
constexpr std::size_t kMaxDepth = 64;

std::string shape_text(std::span<const std::int64_t> shape) {
  std::string text = "[";
  for (std::size_t d = 0; d < shape.size(); ++d) text += (d ? "," : "") + std::to_string(shape[d]);
  return text + "]";
}

// Element count of a shape, or -1 when an extent is negative.
std::int64_t element_count(std::span<const std::int64_t> shape) {
  std::int64_t count = 1;
  for (std::int64_t extent : shape) {
    if (extent < 0) return -1;
    count *= extent;
  }
  return count;
}

// A handler that returns an inconsistent result has a bug; the client gets an error reply.
void check_result(const ServeResult& result, std::size_t batch) {
  const auto& shape = result.actions_shape;
  if (shape.size() != 3 || shape[0] != static_cast<std::int64_t>(batch) ||
      element_count(shape) != static_cast<std::int64_t>(result.normalized_actions.size())) {
    throw std::runtime_error("policy handler returned " + std::to_string(result.normalized_actions.size()) +
                             " normalized_actions with actions_shape " + shape_text(shape) + " for a batch of " +
                             std::to_string(batch) + " (needs [B, chunk, dim] holding every value)");
  }
  for (std::size_t i = 0; i < result.extras.size(); ++i) {
    const NamedArray& extra = result.extras[i];
    if (extra.name.empty() || extra.name == "normalized_actions" || extra.name == "forward_time") {
      throw std::runtime_error("policy handler returned an extra named '" + extra.name + "', a reserved name");
    }
    for (std::size_t j = 0; j < i; ++j) {
      if (result.extras[j].name == extra.name) {
        throw std::runtime_error("policy handler returned the extra '" + extra.name + "' twice");
      }
    }
    std::int64_t count = element_count(extra.shape);
    if (count < 0 || static_cast<std::uint64_t>(count) * 4 != extra.bytes.size()) {
      throw std::runtime_error("policy handler returned the extra '" + extra.name + "' with " +
                               std::to_string(extra.bytes.size()) + " bytes for shape " + shape_text(extra.shape));
    }
  }
}

}  // namespace

MessageRouter::MessageRouter(const ServeSpec& spec, const InferHandler& handler)
    : spec_(spec), handler_(handler), zone_(kZoneChunkBytes) {}

std::span<const char> MessageRouter::route(std::span<const char> message) {
  reply_.clear();
  last_error_.reset();
  zone_.clear();
  msgpack::object object;
  try {
    // No container can hold more entries than the message has bytes: bounding the counts by the
    // size keeps a five-byte message from reserving gigabytes for a claimed 2^32-entry list.
    std::size_t bound = message.size();
    msgpack::unpack_limit limit(bound, bound, bound, bound, bound, kMaxDepth);
    std::size_t offset = 0;
    object = msgpack::unpack(zone_, message.data(), message.size(), offset, reference_in_place, nullptr, limit);
    if (offset != message.size()) {
      throw InputError(std::to_string(message.size() - offset) + " bytes follow the first msgpack object");
    }
  } catch (const std::exception& error) {
    pack_error("inference_result", nullptr, std::string("message is not msgpack: ") + error.what());
    return {reply_.data(), reply_.size()};
  }
  route_object(object);
  return {reply_.data(), reply_.size()};
}

void MessageRouter::route_object(const msgpack::object& message) {
  if (message.type != msgpack::type::MAP) {
    pack_error("inference_result", nullptr,
               "message is a msgpack " + std::string(type_name(message)) + ", not a map");
    return;
  }
  const msgpack::object* request_id = find_key(message, "request_id");
  std::string_view type = "infer";
  if (const msgpack::object* field = find_key(message, "type")) {
    std::optional<std::string_view> text = as_bytes(*field);
    if (!text) {
      pack_error("unknown", request_id, "'type' is a " + std::string(type_name(*field)) + ", not a string");
      return;
    }
    type = *text;
  }
  if (type == "ping") {
    pack_header("ok", "ping", request_id, 0);
  } else if (type == "infer" || type == "predict_action") {
    reply_infer(message, request_id);
  } else {
    pack_error("unknown", request_id, "Unsupported message type '" + std::string(type) + "'");
  }
}

void MessageRouter::reply_infer(const msgpack::object& message, const msgpack::object* request_id) {
  try {
    batch_.read(message, spec_);
    auto start = std::chrono::steady_clock::now();
    handler_(batch_.examples(), result_);
    double forward_time = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    check_result(result_, batch_.examples().size());
    pack_result(request_id, forward_time);
  } catch (const std::exception& error) {
    pack_error("inference_result", request_id, error.what());
  } catch (...) {
    pack_error("inference_result", request_id, "policy handler failed with an exception that is not a std::exception");
  }
}

void MessageRouter::pack_header(std::string_view status, std::string_view type, const msgpack::object* request_id,
                                std::uint32_t extra_fields) {
  Packer packer(reply_);
  packer.pack_map(4 + extra_fields);
  pack_str(packer, "status");
  pack_str(packer, status);
  pack_str(packer, "ok");
  status == "ok" ? packer.pack_true() : packer.pack_false();
  pack_str(packer, "type");
  pack_str(packer, type);
  pack_str(packer, "request_id");
  // As the authors' server: msg.get("request_id", "default").
  if (request_id != nullptr) {
    packer.pack(*request_id);
  } else {
    pack_str(packer, "default");
  }
}

void MessageRouter::pack_error(std::string_view type, const msgpack::object* request_id, const std::string& message) {
  reply_.clear();
  pack_header("error", type, request_id, 1);
  Packer packer(reply_);
  pack_str(packer, "error");
  packer.pack_map(1);
  pack_str(packer, "message");
  pack_str(packer, message);
  last_error_ = message;
}

void MessageRouter::pack_result(const msgpack::object* request_id, double forward_time) {
  pack_header("ok", "inference_result", request_id, 1);
  Packer packer(reply_);
  pack_str(packer, "data");
  packer.pack_map(static_cast<std::uint32_t>(2 + result_.extras.size()));
  pack_str(packer, "normalized_actions");
  const auto* actions = reinterpret_cast<const std::uint8_t*>(result_.normalized_actions.data());
  pack_ndarray(packer, "<f4", result_.actions_shape, {actions, result_.normalized_actions.size() * sizeof(float)});
  pack_str(packer, "forward_time");
  packer.pack_double(forward_time);
  for (const NamedArray& extra : result_.extras) {
    pack_str(packer, extra.name);
    pack_ndarray(packer, extra.dtype == ArrayDType::f32 ? "<f4" : "<i4", extra.shape, extra.bytes);
  }
}

std::string pack_metadata(const nlohmann::json& metadata) {
  if (!metadata.is_object()) {
    throw InputError(std::string("policy server metadata must be a JSON object, not ") + metadata.type_name());
  }
  msgpack::sbuffer buffer;
  Packer packer(buffer);
  pack_json(packer, metadata);
  return std::string(buffer.data(), buffer.size());
}

}  // namespace loopvla::serve
