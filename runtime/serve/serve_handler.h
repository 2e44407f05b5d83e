// What the policy server hands a model and what it expects back (StarVLA's websocket policy
// protocol; runtime/serve/policy_server.h serves it). The server decodes and validates a request,
// calls the handler with views into the request's bytes, and encodes the handler's result. Both
// sides reuse their buffers: a handler fills `ServeResult&` in place (assigning into vectors that
// keep their capacity), so a steady stream of same-shaped requests allocates nothing new.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace loopvla::serve {

// One camera frame as the client sent it: height x width x 3 uint8 (RGB, row-major), pointing
// into the request message. Valid only during the handler call.
struct ImageView {
  int height = 0;
  int width = 0;
  const std::uint8_t* pixels = nullptr;  // height * width * 3 bytes
};

// One entry of a request's `examples`: the frames in the client's order (LIBERO: primary, wrist)
// and the instruction text (UTF-8 as sent).
struct ServeExample {
  std::vector<ImageView> images;
  std::string lang;
};

// What the server checks before it calls the handler; a request that disagrees gets an error reply.
struct ServeSpec {
  int views = 2;   // images per example, exactly
  int height = 0;  // frame height the model expects; 0 accepts any
  int width = 0;   // frame width the model expects; 0 accepts any
};

enum class ArrayDType { f32, i32 };

// An extra array of the reply's `data` map (halting trace, un-normalized actions, ...), sent as a
// msgpack-numpy ndarray under `name`. `bytes` holds the elements little-endian in C order.
struct NamedArray {
  std::string name;
  ArrayDType dtype = ArrayDType::f32;
  std::vector<std::int64_t> shape;
  std::vector<std::uint8_t> bytes;

  // Set dtype and shape and size `bytes` for them (reusing its capacity); the returned span is
  // where the handler writes the elements.
  std::span<float> resize_f32(std::span<const std::int64_t> new_shape);
  std::span<std::int32_t> resize_i32(std::span<const std::int64_t> new_shape);
  // The same, then the values copied in (values.size() must equal the shape's element count).
  void assign_f32(std::span<const float> values, std::span<const std::int64_t> new_shape);
  void assign_i32(std::span<const std::int32_t> values, std::span<const std::int64_t> new_shape);
};

struct ServeResult {
  std::vector<float> normalized_actions;     // [B, chunk, dim] in C order (StarVLA: [B, 8, 7])
  std::vector<std::int64_t> actions_shape;   // {B, chunk, dim}; B must equal the examples' count
  std::vector<NamedArray> extras;            // more entries of `data`, in this order

  // The extra named `name`, appended on first use: handlers call this every request and assign
  // into the entry, so the entry and its buffers are reused. Names must not be
  // `normalized_actions` or `forward_time`.
  NamedArray& extra(std::string_view name);
};

// Runs the model on a batch. Throwing (std::exception) turns into an error reply carrying what();
// the server keeps serving. The server never calls a handler from two threads at once.
using InferHandler = std::function<void(std::span<const ServeExample> examples, ServeResult& result)>;

}  // namespace loopvla::serve
