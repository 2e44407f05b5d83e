/* A hand-written model's half of the C API, shaped like a generated policy.h, so that loopvla's
 * tests compile runtime/policy_api.cpp against it (tests/policy_api_test.cpp defines the rest of
 * the model: a forward pass that copies its features and feeds the halting rule scores the test
 * chooses). */
#ifndef LOOPVLA_POLICY_H
#define LOOPVLA_POLICY_H

#include "runtime/policy_api.h"

#define POLICY_MAX_SEQ_LEN 16
#define POLICY_MAX_ITERATIONS 3

struct policy_inputs {
  int64_t seq_len;
  const int64_t* input_ids; /* i64[S] */
  const float* features;    /* f32[S, 2] */
};

struct policy_outputs {
  int64_t shape_seq_len;
  int64_t shape_iterations;
  const float* hidden_states;   /* F32[seq_len, 2] */
  const float* halting_s;       /* F32[iterations] */
  const float* remaining;       /* F32[iterations + 1] */
  int64_t selected_iteration;   /* i64[] */
};

#endif
