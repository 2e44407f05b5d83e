// Counts heap allocations and threads inside policy_step of a generated runtime (linked against
// its libpolicy.a). Every allocation function of the C library and of C++ goes through the
// counters below; the count must stay at zero from the end of policy_open to policy_close, and the
// process's threads (/proc/self/task) must be the pool's, made at open, before and after the steps.
//   alloc_check WEIGHTS [THREADS] [TEXT_TOKENS]
// Steps a prompt of TEXT_TOKENS (default 40) text tokens and the model's action and sufficiency
// placeholders (policy.h: POLICY_ACTION_TOKEN_ID x POLICY_ACTION_TOKENS, then the sufficiency ones)
// (and, for a vision runtime, camera frames with the image placeholders they need) under several
// recipes, three times each, on a pool of THREADS (default 1), and prints the
// allocations seen in open (must be some: the counters work) and in the steps (must be none).
#include <dirent.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <vector>

#include "policy.h"

extern "C" void* __libc_malloc(size_t);
extern "C" void* __libc_calloc(size_t, size_t);
extern "C" void* __libc_realloc(void*, size_t);
extern "C" void* __libc_memalign(size_t, size_t);

namespace {
bool counting = false;
long allocations = 0;
void note() {
  if (counting) ++allocations;
}
}  // namespace

extern "C" void* malloc(size_t n) {
  note();
  return __libc_malloc(n);
}
extern "C" void* calloc(size_t count, size_t n) {
  note();
  return __libc_calloc(count, n);
}
extern "C" void* realloc(void* p, size_t n) {
  note();
  return __libc_realloc(p, n);
}
extern "C" void* aligned_alloc(size_t alignment, size_t n) {
  note();
  return __libc_memalign(alignment, n);
}
extern "C" int posix_memalign(void** out, size_t alignment, size_t n) {
  note();
  *out = __libc_memalign(alignment, n);
  return *out != nullptr ? 0 : 12;
}

// The threads of this process (entries of /proc/self/task), counted outside the counted regions.
int thread_count() {
  DIR* tasks = opendir("/proc/self/task");
  if (tasks == nullptr) return -1;
  int n = 0;
  while (const dirent* e = readdir(tasks)) n += e->d_name[0] != '.';
  closedir(tasks);
  return n;
}

int main(int argc, char** argv) {
  if (argc < 2 || argc > 4) {
    std::fprintf(stderr, "usage: alloc_check WEIGHTS [THREADS] [TEXT_TOKENS]\n");
    return 2;
  }
  const int threads = argc > 2 ? std::atoi(argv[2]) : 1;
  const int64_t text_tokens = argc > 3 ? std::atoll(argv[3]) : 40;
  std::vector<int64_t> ids;
  for (int64_t t = 1; t <= text_tokens; ++t) ids.push_back(t);
#ifdef POLICY_VIEWS
  // A vision runtime: camera frames (a gradient) through the runtime's preprocessing, and one
  // image placeholder per merged patch of every view.
  std::vector<uint8_t> frames(static_cast<size_t>(POLICY_VIEWS * POLICY_FRAME_HEIGHT * POLICY_FRAME_WIDTH * 3));
  for (size_t i = 0; i < frames.size(); ++i) frames[i] = static_cast<uint8_t>(i * 7 % 256);
  const std::vector<int64_t> grids = POLICY_IMAGE_GRIDS;
  for (size_t g = 0; g + 2 < grids.size(); g += 3) {
    for (int64_t k = 0; k < grids[g] * grids[g + 1] * grids[g + 2] / (POLICY_SPATIAL_MERGE * POLICY_SPATIAL_MERGE); ++k) ids.push_back(POLICY_IMAGE_TOKEN_ID);
  }
#endif
  for (int i = 0; i < POLICY_ACTION_TOKENS; ++i) ids.push_back(POLICY_ACTION_TOKEN_ID);
  for (int i = 0; i < POLICY_SUFFICIENCY_TOKENS; ++i) ids.push_back(POLICY_SUFFICIENCY_TOKEN_ID);
  const int64_t seq = static_cast<int64_t>(ids.size());
  std::vector<int64_t> positions;  // text only: t = h = w = 0..S-1 (one row, or three for M-RoPE)
  for (int row = 0; row < 3; ++row) for (int64_t t = 0; t < seq; ++t) positions.push_back(t);

  char error[512];
  counting = true;  // open allocates (arena, scratch): seeing that proves the counters work
  policy_handle* h = policy_open(argv[1], threads, error, sizeof error);
  counting = false;
  const long open_allocations = allocations;
  allocations = 0;
  if (h == nullptr) {
    std::fprintf(stderr, "open: %s\n", error);
    return 2;
  }
  policy_inputs in{};
  in.seq_len = seq;
  for (int i = 0; i < policy_input_count(); ++i) {
    const policy_tensor spec = policy_input_spec(i);
    if (std::strcmp(spec.name, "input_ids") == 0) policy_set_input(&in, i, ids.data());
    else if (std::strcmp(spec.name, "position_ids") == 0) policy_set_input(&in, i, positions.data());
#ifdef POLICY_VIEWS
    else if (std::strcmp(spec.name, "frames") == 0) policy_set_input(&in, i, frames.data());
    else if (std::strcmp(spec.name, "pixel_values") == 0) continue;  // the frames instead
#endif
    else {
      std::fprintf(stderr, "alloc_check: unexpected input %s\n", spec.name);
      return 2;
    }
  }
#ifdef POLICY_VIEWS
  in.frame_height = POLICY_FRAME_HEIGHT;
  in.frame_width = POLICY_FRAME_WIDTH;
#endif
  const int threads_after_open = thread_count();
  const char* recipes[] = {"fixed:1", "fixed:4", "optimal", "adaptive:0.5", "adaptive:0.99", "adaptive:1"};
  policy_outputs out{};
  int steps = 0;
  for (const char* text : recipes) {
    policy_recipe recipe;
    if (policy_parse_recipe(text, &recipe, error, sizeof error) != 0) {
      std::fprintf(stderr, "recipe %s: %s\n", text, error);
      return 2;
    }
    for (int repeat = 0; repeat < 3; ++repeat) {
      counting = true;
      const int status = policy_step(h, &in, &recipe, &out);
      counting = false;
      if (status != 0) {
        std::fprintf(stderr, "step: %s\n", policy_last_error(h));
        return 2;
      }
      ++steps;
    }
  }
  const int threads_after_steps = thread_count();
  const int pool = policy_threads(h);
  policy_close(h);
  std::printf("policy_open: %ld heap allocations; %d steps: %ld heap allocations inside policy_step\n", open_allocations, steps, allocations);
  std::printf("pool of %d threads; process threads after open %d, after the steps %d\n", pool, threads_after_open, threads_after_steps);
  const bool same_threads = threads_after_open == pool && threads_after_steps == pool;
  return allocations == 0 && open_allocations > 0 && same_threads ? 0 : 1;
}
