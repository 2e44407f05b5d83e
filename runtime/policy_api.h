/* The C API of every generated runtime: what does not depend on the model. A generated project's
 * policy.h includes this header and adds the model's constants and the two structs whose fields
 * are the model's inputs and outputs (policy_inputs, policy_outputs); runtime/policy_api.cpp
 * implements these functions once for every model. C-compatible: robot code may be C.
 */
#ifndef LOOPVLA_RUNTIME_POLICY_API_H
#define LOOPVLA_RUNTIME_POLICY_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct policy_handle policy_handle;
/* Defined by the model's policy.h, one field per input or output, and the step's shape, which
 * runtime/policy_api.cpp reads: policy_inputs.seq_len, policy_outputs.shape_seq_len and
 * policy_outputs.shape_iterations. */
typedef struct policy_inputs policy_inputs;
typedef struct policy_outputs policy_outputs;

typedef enum policy_recipe_kind {
  POLICY_RECIPE_FIXED = 0,
  POLICY_RECIPE_OPTIMAL = 1,
  POLICY_RECIPE_ADAPTIVE = 2,
  POLICY_RECIPE_REMAINING = 3 /* stop once the remaining mass r(n+1) < theta (StarVLA) */
} policy_recipe_kind;
typedef struct policy_recipe {
  policy_recipe_kind kind;
  int64_t fixed_iteration; /* fixed:k, 1..N */
  double theta;            /* adaptive:theta, (0, 1]; remaining:tau, [0, 1] */
} policy_recipe;

/* Maps the packed weights file, checks its header (magic, version, layout, sizes) and starts the
 * kernels' thread pool: `threads` threads (the caller's one included), 0 for the CPUs this process
 * may run on (its affinity mask). Outputs do not depend on the thread count. NULL on failure, the
 * reason in error (error_size > 0). The payload is neither read nor copied here (open takes
 * milliseconds at any model size): its checksum is policy_verify_weights' job. */
policy_handle* policy_open(const char* weights_path, int threads, char* error, size_t error_size);
/* Reads the whole weights payload once and compares its checksum with the header's: 0 when they
 * agree, else non-zero with the reason in error ("... checksum mismatch ...: the file is
 * corrupt"). Open does not do this (it would cost a pass over the file, ~1 s per 2 GB); call it
 * once where integrity matters — after installing weights.bin, at boot, or on another thread
 * while steps run (it only reads the file; it does not use the handle's pool). */
int policy_verify_weights(const policy_handle* handle, char* error, size_t error_size);
/* The thread count the handle's kernels run on (0 for a NULL handle). */
int policy_threads(const policy_handle* handle);
/* One control step: 0 on success, else non-zero and policy_last_error says why. recipe NULL: the
 * model's default. Worst case: N iterations; no heap allocation, no I/O, no thread started. One
 * step at a time per handle (the handle's pool runs one job at a time). */
int policy_step(policy_handle* handle, const policy_inputs* inputs, const policy_recipe* recipe, policy_outputs* outputs);
const char* policy_last_error(const policy_handle* handle);
void policy_close(policy_handle* handle);

/* Words in: sets inputs->input_ids (and position_ids, when the model takes them) and
 * inputs->seq_len from a UTF-8 instruction, the prompt built as `loopvla run --instruction` builds
 * it (the model's prompt rule, the Qwen3-VL chat prompt with one vision block per view, the loop's
 * placeholders). The ids live in the handle until the next call or policy_close. Runs before a
 * step and may allocate (the tokenizer's work); the handle's buffers do not grow across calls.
 * 0 on success, else non-zero and policy_last_error says why (a runtime generated without a
 * tokenizer: policy.h lacks POLICY_HAS_INSTRUCTION; invalid UTF-8; a prompt above POLICY_MAX_SEQ_LEN). */
int policy_set_instruction(policy_handle* handle, policy_inputs* inputs, const char* utf8);
/* StarVLA policies (policy.h defines POLICY_HAS_ACTION_STATISTICS): `count` values of normalized
 * actions (a step's `action`, [POLICY_CHUNK, POLICY_ACTION_DIM]; count a multiple of
 * POLICY_ACTION_DIM) un-normalized into `out` as the authors' LIBERO client does: clip to [-1, 1],
 * the last dimension thresholded at 0.5 to {0, 1}, masked dimensions 0.5 (a + 1)(max - min) + min.
 * 0, or non-zero when the model has no action statistics or count does not fit. */
int policy_unnormalize_actions(const float* normalized, int64_t count, float* out);

/* "fixed:K", "optimal", "adaptive", "adaptive:THETA" or "remaining:TAU"; 0 on success. */
int policy_parse_recipe(const char* text, policy_recipe* recipe, char* error, size_t error_size);
policy_recipe policy_default_recipe(void);

/* Inputs and outputs by index, for generic tools (the policy program). */
typedef enum policy_dtype { POLICY_F32 = 0, POLICY_I64 = 1, POLICY_U8 = 2 } policy_dtype;
#define POLICY_MAX_RANK 8
typedef struct policy_tensor {
  const char* name;
  policy_dtype dtype;
  int rank;
  int64_t shape[POLICY_MAX_RANK]; /* input specs: -1 is S */
  const void* data;
} policy_tensor;
int policy_input_count(void);
policy_tensor policy_input_spec(int index); /* name NULL: no such input */
int policy_set_input(policy_inputs* inputs, int index, const void* data);
/* The input that may be given instead of input `index` (camera frames or pixel_values), or -1. */
int policy_input_alternative(int index);
int policy_output_count(void);
policy_tensor policy_output(const policy_outputs* outputs, int index); /* name NULL: no such output */

#ifdef __cplusplus
}
#endif

#endif
