#include "runtime/serve/policy_server.h"

#include <chrono>
#include <csignal>
#include <iostream>
#include <mutex>
#include <thread>
#include <vector>

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include "runtime/error.h"
#include "runtime/serve/message_router.h"

namespace loopvla::serve {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;

class Session;

// Threads: every socket operation and all of this struct's state live on the thread that runs
// `io` (the caller of run()); inferences run one after another on `worker`, which runs `inference`.
struct PolicyServer::Impl {
  Impl(ServeOptions server_options, ServeSpec server_spec, InferHandler server_handler);

  void log(std::string_view line);
  void accept_next();
  void shut_down();  // on the io thread: no new connections, every open one closed

  ServeOptions options;
  ServeSpec spec;
  InferHandler handler;
  std::string metadata;  // packed once
  std::mutex log_mutex;
  net::io_context io{1};
  net::io_context inference{1};
  net::executor_work_guard<net::io_context::executor_type> inference_work{inference.get_executor()};
  tcp::acceptor acceptor{io};
  net::signal_set signals{io};
  net::steady_timer accept_retry{io};
  std::vector<std::weak_ptr<Session>> sessions;
  bool stopped = false;
  std::thread worker;
};

// One websocket connection: handshake, metadata, then read -> infer (on the worker) -> write,
// one message at a time. Buffers are the connection's and keep their capacity between messages.
class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(tcp::socket socket, PolicyServer::Impl& server)
      : ws_(std::move(socket)), server_(server), router_(server.spec, server.handler) {
    beast::error_code ignored;
    tcp::endpoint remote = beast::get_lowest_layer(ws_).socket().remote_endpoint(ignored);
    peer_ = remote.address().to_string() + ":" + std::to_string(remote.port());
  }

  void start() {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.set_option(websocket::permessage_deflate{});  // compression off (both roles disabled)
    ws_.read_message_max(0);                           // 0: no limit, as the authors' max_size=None
    ws_.auto_fragment(false);
    ws_.async_accept([self = shared_from_this()](beast::error_code error) { self->on_accept(error); });
  }

  void close() {
    beast::error_code ignored;
    beast::get_lowest_layer(ws_).socket().close(ignored);
  }

 private:
  void on_accept(beast::error_code error) {
    if (error) return server_.log("handshake with " + peer_ + " failed: " + error.message());
    server_.log("connection from " + peer_ + " opened");
    ws_.binary(true);
    ws_.async_write(net::buffer(server_.metadata), [self = shared_from_this()](beast::error_code e, std::size_t) {
      if (e) return self->end(e);
      self->read_next();
    });
  }

  void read_next() {
    ws_.async_read(in_, [self = shared_from_this()](beast::error_code error, std::size_t) {
      if (error) return self->end(error);
      net::post(self->server_.inference, [self] { self->infer(); });
    });
  }

  // On the worker thread: the io thread leaves this connection alone until the reply is posted.
  void infer() {
    auto message = in_.cdata();
    reply_ = router_.route({static_cast<const char*>(message.data()), message.size()});
    if (router_.last_reply_is_error()) {
      server_.log("error reply to " + peer_ + ": " + std::string(router_.last_error()));
    }
    net::post(ws_.get_executor(), [self = shared_from_this()] { self->write_reply(); });
  }

  void write_reply() {
    ws_.async_write(net::buffer(reply_.data(), reply_.size()), [self = shared_from_this()](beast::error_code error, std::size_t) {
      if (error) return self->end(error);
      self->in_.consume(self->in_.size());
      self->read_next();
    });
  }

  void end(beast::error_code error) {
    if (error == websocket::error::closed || error == net::error::eof || error == net::error::operation_aborted ||
        error == net::error::connection_reset) {
      server_.log("connection from " + peer_ + " closed");
    } else {
      server_.log("connection from " + peer_ + " ended: " + error.message());
    }
  }

  websocket::stream<beast::tcp_stream> ws_;
  PolicyServer::Impl& server_;
  MessageRouter router_;
  beast::flat_buffer in_;
  std::span<const char> reply_;
  std::string peer_;
};

namespace {

void check_spec(const ServeSpec& spec) {
  if (spec.views < 1 || spec.height < 0 || spec.width < 0) {
    throw InputError("policy server spec needs views >= 1 and height, width >= 0 (0: any), got views " +
                     std::to_string(spec.views) + ", " + std::to_string(spec.height) + "x" + std::to_string(spec.width));
  }
}

}  // namespace

PolicyServer::Impl::Impl(ServeOptions server_options, ServeSpec server_spec, InferHandler server_handler)
    : options(std::move(server_options)), spec(server_spec), handler(std::move(server_handler)) {
  check_spec(spec);
  if (!handler) throw InputError("policy server needs an inference handler");
  metadata = pack_metadata(options.metadata);
  std::string where = options.host + ":" + std::to_string(options.port);
  beast::error_code error;
  tcp::resolver resolver(io);
  auto endpoints = resolver.resolve(options.host, std::to_string(options.port), tcp::resolver::passive, error);
  if (error || endpoints.empty()) throw InputError("cannot listen on " + where + ": " + error.message());
  tcp::endpoint endpoint = endpoints.begin()->endpoint();
  acceptor.open(endpoint.protocol(), error);
  if (!error) acceptor.set_option(net::socket_base::reuse_address(true), error);
  if (!error) acceptor.bind(endpoint, error);
  if (!error) acceptor.listen(net::socket_base::max_listen_connections, error);
  if (error) throw InputError("cannot listen on " + where + ": " + error.message());
}

void PolicyServer::Impl::log(std::string_view line) {
  std::lock_guard<std::mutex> lock(log_mutex);
  if (options.log) {
    options.log(line);
  } else {
    std::cerr << "policy server: " << line << std::endl;
  }
}

void PolicyServer::Impl::accept_next() {
  acceptor.async_accept([this](beast::error_code error, tcp::socket socket) {
    if (stopped) return;
    if (error) {
      // Out of file descriptors, say: try again shortly instead of spinning on the error.
      log("accept failed: " + error.message());
      accept_retry.expires_after(std::chrono::milliseconds(100));
      accept_retry.async_wait([this](beast::error_code wait_error) {
        if (!wait_error && !stopped) accept_next();
      });
      return;
    }
    auto session = std::make_shared<Session>(std::move(socket), *this);
    std::erase_if(sessions, [](const std::weak_ptr<Session>& s) { return s.expired(); });
    sessions.push_back(session);
    session->start();
    accept_next();
  });
}

void PolicyServer::Impl::shut_down() {
  if (stopped) return;
  stopped = true;
  beast::error_code ignored;
  acceptor.close(ignored);
  signals.cancel(ignored);
  accept_retry.cancel();
  for (const std::weak_ptr<Session>& weak : sessions) {
    if (std::shared_ptr<Session> session = weak.lock()) session->close();
  }
  sessions.clear();
}

PolicyServer::PolicyServer(ServeOptions options, ServeSpec spec, InferHandler handler)
    : impl_(std::make_unique<Impl>(std::move(options), spec, std::move(handler))) {}

PolicyServer::~PolicyServer() {
  if (impl_->worker.joinable()) {
    impl_->inference.stop();
    impl_->worker.join();
  }
}

std::uint16_t PolicyServer::port() const {
  beast::error_code ignored;
  return impl_->acceptor.local_endpoint(ignored).port();
}

void PolicyServer::run() {
  Impl& impl = *impl_;
  if (impl.options.stop_on_signals) {
    impl.signals.add(SIGINT);
    impl.signals.add(SIGTERM);
    impl.signals.async_wait([&impl](beast::error_code error, int) {
      if (!error) impl.shut_down();
    });
  }
  impl.accept_next();
  impl.worker = std::thread([&impl] { impl.inference.run(); });
  // Returns once shut_down() has closed the acceptor and every connection has ended.
  impl.io.run();
  impl.inference_work.reset();
  impl.inference.stop();
  impl.worker.join();
}

void PolicyServer::stop() {
  net::post(impl_->io, [impl = impl_.get()] { impl->shut_down(); });
}

}  // namespace loopvla::serve
