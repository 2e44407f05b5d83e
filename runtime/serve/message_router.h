// One connection's request/reply logic of StarVLA's policy server, without the network:
// bytes of a client message in, bytes of the reply out. Routing follows the authors'
// websocket_policy_server.py (_route_message): `type` defaults to "infer"; "ping" answers
// {"status": "ok", "ok": true, "type": "ping", "request_id"}; "infer" / "predict_action" run the
// handler and answer
//   {"status": "ok", "ok": true, "type": "inference_result", "request_id",
//    "data": {"normalized_actions": f32 ndarray [B, chunk, dim], "forward_time": seconds, extras...}};
// anything else, and every malformed message, answers
//   {"status": "error", "ok": false, "type": ..., "request_id", "error": {"message": ...}}.
// request_id is echoed as sent (any msgpack value), "default" when absent (as the authors' server).
#pragma once

#include <span>
#include <string>
#include <string_view>

#include <msgpack.hpp>
#include <nlohmann/json.hpp>

#include "runtime/serve/example_batch.h"
#include "runtime/serve/serve_handler.h"

namespace loopvla::serve {

class MessageRouter {
 public:
  // `handler` is not owned and must outlive the router. Routers of several connections may share
  // one handler; the caller serializes route() calls across them (PolicyServer does).
  MessageRouter(const ServeSpec& spec, const InferHandler& handler);

  // Decodes one message, runs it, encodes the reply; never throws for bad input (it becomes an
  // error reply). The reply and `message` must stay valid until the next call: examples handed to
  // the handler point into `message`, the reply into the router's buffer.
  std::span<const char> route(std::span<const char> message);

  // Whether the last reply was an error, and its message (for the server's log).
  bool last_reply_is_error() const { return last_error_.has_value(); }
  std::string_view last_error() const { return last_error_ ? std::string_view(*last_error_) : std::string_view(); }

 private:
  void route_object(const msgpack::object& message);
  void reply_infer(const msgpack::object& message, const msgpack::object* request_id);
  void pack_header(std::string_view status, std::string_view type, const msgpack::object* request_id,
                   std::uint32_t extra_fields);
  void pack_error(std::string_view type, const msgpack::object* request_id, const std::string& message);
  void pack_result(const msgpack::object* request_id, double forward_time);

  ServeSpec spec_;
  const InferHandler& handler_;
  msgpack::zone zone_;       // the decoded message's objects; cleared, not freed, per message
  msgpack::sbuffer reply_;   // keeps its capacity across replies
  ExampleBatch batch_;
  ServeResult result_;
  std::optional<std::string> last_error_;
};

// The metadata the server sends on connect, as msgpack. Throws InputError unless it is an object.
std::string pack_metadata(const nlohmann::json& metadata);

}  // namespace loopvla::serve
