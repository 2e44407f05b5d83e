// `policy --serve`: the policy program's server mode (runtime/policy_serve.cpp, built only where
// Boost and msgpack-cxx were found: POLICY_WITH_SERVER).
#pragma once

#include <cstdint>
#include <string>

#include "runtime/policy_api.h"

namespace loopvla::policy_program {

struct ServeArgs {
  std::string host = "127.0.0.1";
  std::uint16_t port = 0;  // 0: a free port, printed once bound ("serving MODEL on HOST:PORT")
  std::string model;       // shown in the metadata sent on connect
};

// Serves `handle` until SIGINT / SIGTERM. Throws InputError when the model cannot be served (no
// frames or no tokenizer) or the address cannot be bound.
int serve_policy(policy_handle* handle, const policy_recipe& recipe, const ServeArgs& args);

}  // namespace loopvla::policy_program
