// The policy server around the fake policy (tests/serve/fake_policy.h), for the Python client
// tests: prints "listening on PORT" once it is bound (use --port 0 for a free port), serves until
// SIGINT / SIGTERM.
#include <chrono>
#include <functional>
#include <iostream>

#include <CLI/CLI.hpp>

#include "runtime/error.h"
#include "runtime/serve/policy_server.h"
#include "tests/serve/fake_policy.h"

// Under AddressSanitizer freed memory sits in quarantine, so the client cannot bound RSS growth.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kAddressSanitizer = true;
#else
constexpr bool kAddressSanitizer = false;
#endif

int main(int argc, char** argv) {
  CLI::App app{"loopvla's policy server around a deterministic fake policy (tests only)"};
  loopvla::serve::ServeOptions options;
  loopvla::serve::ServeSpec spec;
  int delay_ms = 0;
  app.add_option("--host", options.host, "address to listen on");
  app.add_option("--port", options.port, "port; 0 picks a free one");
  app.add_option("--views", spec.views, "images per example");
  app.add_option("--height", spec.height, "frame height (0: any)");
  app.add_option("--width", spec.width, "frame width (0: any)");
  app.add_option("--delay-ms", delay_ms, "sleep inside each inference");
  CLI11_PARSE(app, argc, argv);

  options.metadata = {{"env", "fake"}, {"server", "loopvla"}, {"views", spec.views},
                      {"image_height", spec.height}, {"image_width", spec.width}, {"action_chunk", 8},
                      {"action_dim", 7}, {"address_sanitizer", kAddressSanitizer}};
  try {
    loopvla::serve::test::FakePolicy policy{std::chrono::milliseconds(delay_ms)};
    loopvla::serve::PolicyServer server(options, spec, std::ref(policy));
    std::cout << "listening on " << server.port() << std::endl;
    server.run();
  } catch (const loopvla::InputError& error) {
    std::cerr << "error: " << error.what() << "\n";
    return 2;
  }
  return 0;
}
