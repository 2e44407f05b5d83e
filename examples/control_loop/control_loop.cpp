// A fixed-rate control loop around a generated LoopVLA runtime (policy.h): every period it reads
// the next observation, runs one policy step and prints the first action of the chunk and the
// halting decision. Observations come from a text file, one per line: the prompt's token ids
// (what a tokenizer makes of the instruction and the robot state); the placeholders the model
// needs are appended here. A real robot would read its sensors instead and send the action chunk
// to its controller.
//
//   control_loop WEIGHTS OBSERVATIONS [--hz 10] [--recipe adaptive:0.68]
//
// The loop itself allocates nothing: buffers are sized once from POLICY_MAX_SEQ_LEN.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "policy.h"

namespace {

// Token ids of one observation line, then the action and sufficiency placeholders.
int64_t layout_prompt(const std::string& line, std::vector<int64_t>& ids, std::vector<int64_t>& positions) {
  std::istringstream in(line);
  int64_t n = 0;
  for (int64_t id; in >> id && n < POLICY_MAX_SEQ_LEN - POLICY_ACTION_TOKENS - POLICY_SUFFICIENCY_TOKENS;) ids[static_cast<size_t>(n++)] = id;
  for (int i = 0; i < POLICY_ACTION_TOKENS; ++i) ids[static_cast<size_t>(n++)] = POLICY_ACTION_TOKEN_ID;
  for (int i = 0; i < POLICY_SUFFICIENCY_TOKENS; ++i) ids[static_cast<size_t>(n++)] = POLICY_SUFFICIENCY_TOKEN_ID;
  // Text only: every position row (t, h, w for M-RoPE models) counts 0..S-1.
  for (int row = 0; row < 3; ++row) {
    for (int64_t t = 0; t < n; ++t) positions[static_cast<size_t>(row * n + t)] = t;
  }
  return n;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: control_loop WEIGHTS OBSERVATIONS [--hz HZ] [--recipe R]\n");
    return 2;
  }
  double hz = 10;
  const char* recipe_text = nullptr;
  for (int i = 3; i + 1 < argc; i += 2) {
    if (std::strcmp(argv[i], "--hz") == 0) hz = std::atof(argv[i + 1]);
    else if (std::strcmp(argv[i], "--recipe") == 0) recipe_text = argv[i + 1];
  }
  char error[512];
  policy_recipe recipe = policy_default_recipe();
  if (recipe_text != nullptr && policy_parse_recipe(recipe_text, &recipe, error, sizeof error) != 0) {
    std::fprintf(stderr, "control_loop: %s\n", error);
    return 2;
  }
  policy_handle* policy = policy_open(argv[1], 0, error, sizeof error);  // 0 threads: the CPUs this process may run on
  if (policy == nullptr) {
    std::fprintf(stderr, "control_loop: %s\n", error);
    return 2;
  }
  std::ifstream observations(argv[2]);
  if (!observations) {
    std::fprintf(stderr, "control_loop: cannot read %s\n", argv[2]);
    policy_close(policy);
    return 2;
  }

  std::vector<int64_t> ids(POLICY_MAX_SEQ_LEN), positions(3 * POLICY_MAX_SEQ_LEN);
  policy_inputs in{};
  in.input_ids = ids.data();
  in.position_ids = positions.data();
  policy_outputs out{};
  const auto period = std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(1.0 / hz));
  const auto start = std::chrono::steady_clock::now();
  auto next = start;
  int cycle = 0, overruns = 0;
  for (std::string line; std::getline(observations, line); ++cycle) {
    std::this_thread::sleep_until(next);
    const auto tick = std::chrono::steady_clock::now();
    in.seq_len = layout_prompt(line, ids, positions);
    if (policy_step(policy, &in, &recipe, &out) != 0) {
      std::fprintf(stderr, "control_loop: cycle %d: %s\n", cycle, policy_last_error(policy));
      policy_close(policy);
      return 1;
    }
    const double step_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - tick).count();
    std::printf("t=%6.3f s  step %6.2f ms  iterations %lld/%d, selected %lld  s", std::chrono::duration<double>(tick - start).count(), step_ms,
                static_cast<long long>(out.iterations_run), POLICY_MAX_ITERATIONS, static_cast<long long>(out.selected_iteration));
    for (int64_t n = 0; n < out.iterations_run; ++n) std::printf(" %.3f", static_cast<double>(out.halting_s[n]));
    std::printf("  action[0] =");
    for (int j = 0; j < POLICY_ACTION_DIM; ++j) std::printf(" %+.4f", static_cast<double>(out.action[j]));
    std::printf("\n");
    next += period;
    if (std::chrono::steady_clock::now() > next) ++overruns;
  }
  policy_close(policy);
  std::printf("%d cycles at %.1f Hz, %d overran the period\n", cycle, hz, overruns);
  return 0;
}
