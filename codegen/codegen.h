// `loopvla codegen` and `loopvla build`: one model file -> a self-contained project directory
//
//   DIR/model.cpp        the forward pass, specialized (codegen/emit_model.h)
//   DIR/policy.h         its C API's model half (runtime/policy_api.h has the functions)
//   DIR/weights.bin      packed weights (runtime/packed_weights.h)
//   DIR/CMakeLists.txt   builds libpolicy.a and the `policy` program
//   DIR/runtime/...      the runtime sources they compile (kernels, halting, the C API, file I/O)
//
// and, for build, DIR/build/policy and DIR/build/libpolicy.a.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "runtime/preprocess/image_preprocess.h"

namespace loopvla::codegen {

// Camera frames the generated runtime preprocesses itself (a model with a vision tower): `views`
// RGB uint8 frames of height x width, each preprocessed as transformers' image processor with
// `config` to the grid the tower was converted for (graph attribute image_grids, in order).
struct FrameInput {
  int64_t views = 0, height = 0, width = 0;
  PreprocessorConfig config;
  std::string config_json;  // preprocessor_config.json as read; copied into the project for `verify`
};

// The action statistics of a StarVLA policy (loopvla.config starvla.action_statistics): the
// runtime's policy_unnormalize_actions applies the LIBERO client's rule with them.
struct ActionStatistics {
  std::vector<double> min, max;
  std::vector<bool> mask;
};

// Words in (runtime/policy_instruction.h): the tokenizer packed beside the weights and the model's
// prompt rule, so policy_set_instruction builds input_ids as `loopvla run --instruction` does.
struct InstructionInput {
  std::string tokenizer_json;                     // written verbatim as DIR/tokenizer.json
  std::string prompt_template = "{instruction}";  // StarVLA: its CoT prompt
  std::string instruction_suffix;                 // StarVLA: the action request with its placeholders
  std::optional<ActionStatistics> statistics;
};

struct CodegenOptions {
  int64_t max_seq_len = 0;  // 0: the graph's bound, at most kDefaultMaxSeqLen
  std::string source;       // shown in the generated files' header comments
  std::optional<FrameInput> frames;
  std::optional<InstructionInput> instruction;
};

// The policy.h macros and the instruction.cpp of a project with a tokenizer: the rule's strings,
// the image pads of the compiled views (image_grids, merged by `merge`), the placeholders of the
// graph's token_positions nodes, the action statistics. InputError when they do not fit the graph.
std::string instruction_macros(const Graph& graph, const InstructionInput& instruction);
std::string instruction_source(const Graph& graph, const InstructionInput& instruction, int64_t merge);

// Whether the graph has a top-level input named `name`.
bool graph_has_input(const Graph& graph, const std::string& name);

// The tower's grids (t, h, w per image) from the graph attribute image_grids; none without a tower.
std::vector<int64_t> image_grids_of(const Graph& graph);

// Checks `frames` against the graph: a tower exists, views = its images, every grid t = 1 and
// each frame preprocessed to its grid (smart_resize). InputError naming the mismatch.
void check_frame_input(const Graph& graph, const FrameInput& frames);

inline constexpr int64_t kDefaultMaxSeqLen = 1024;

struct CodegenReport {
  int64_t max_seq_len = 0;
  int64_t weights_bytes = 0;
  size_t files = 0;
};

// Writes the project into `dir` (built under a temporary name and renamed into place; an existing
// `dir` is replaced only when it is itself a generated project). Folds the vision tower's grid
// constants into `graph` first (fold_vision_constants). Throws InputError for graphs codegen
// cannot express, naming the op.
CodegenReport generate_project(Graph& graph, const std::string& dir, const CodegenOptions& options);

// Configures and builds DIR/build with CMake (the compiler loopvla was built with, Release).
// Throws InputError with the end of the build log when the build fails.
void build_project(const std::string& dir);

// Whether `dir` holds a generated project (policy.h and model.cpp with the generator's mark).
bool is_generated_project(const std::string& dir);

// The built policy program of a generated project, or "" when it has not been built.
std::string built_policy_program(const std::string& dir);

// The shell command that runs `program` on an inputs file, writing outputs (and, when not empty,
// with a recipe; when threads > 0, on that many threads), its stdout and stderr going to `log`.
std::string policy_command(const std::string& program, const std::string& inputs, const std::string& outputs, const std::string& recipe,
                           int threads, const std::string& log);

}  // namespace loopvla::codegen
