// StarVLA's websocket policy server (the authors' deployment/model_server protocol), so their
// evaluation clients (websocket_policy_client.py, LIBERO's model2libero_interface.py) drive a
// loopvla runtime unchanged. Boost.Beast websockets on Boost.Asio; messages are msgpack with
// msgpack-numpy arrays (runtime/serve/message_router.h has the routing and reply formats).
//
// - On connect the server sends the metadata map (msgpack), then answers each message in turn.
// - One request at a time per connection; connections are served concurrently, but every
//   inference runs on one thread, so the handler (the model, single-instance) never overlaps.
// - Websocket ping frames are answered while a connection waits for its next message (clients
//   send keepalives); during a connection's own inference its pings wait, as in the authors'
//   asyncio server, whose handler blocks its event loop.
// - Compression off, no message size limit (as the authors' server: compression=None, max_size=None).
//
// Use (the generated `policy --serve PORT`):
//   serve::ServeOptions options;  options.port = port;  options.metadata = {{"env", "libero"}};
//   serve::PolicyServer server(options, serve::ServeSpec{2, 0, 0},
//       [&](std::span<const serve::ServeExample> batch, serve::ServeResult& out) { ... });
//   server.run();  // until SIGINT / SIGTERM
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "runtime/serve/serve_handler.h"

namespace loopvla::serve {

struct ServeOptions {
  std::string host = "0.0.0.0";  // an address or a host name to listen on
  std::uint16_t port = 10093;    // 0 picks a free port: read it back with PolicyServer::port()
  nlohmann::json metadata = nlohmann::json::object();  // sent on connect, e.g. {"env": "libero", ...}
  bool stop_on_signals = true;   // SIGINT / SIGTERM make run() return
  // Receives one line per event (connection opened/closed, error replies); default: stderr.
  std::function<void(std::string_view)> log;
};

class PolicyServer {
 public:
  // Binds and listens at once, so a bad host or a taken port fails here with an InputError
  // ("cannot listen on HOST:PORT: ...") and port() is known before run().
  PolicyServer(ServeOptions options, ServeSpec spec, InferHandler handler);
  ~PolicyServer();
  PolicyServer(const PolicyServer&) = delete;
  PolicyServer& operator=(const PolicyServer&) = delete;

  std::uint16_t port() const;  // the bound port (the chosen one when options.port was 0)
  // Serves until stop() (or a signal, with stop_on_signals); open connections are closed on return.
  void run();
  // Thread-safe; may be called before run() (run() then returns at once) or from a handler.
  void stop();

  struct Impl;  // opaque (policy_server.cpp); public only so that its connections can name it

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace loopvla::serve
