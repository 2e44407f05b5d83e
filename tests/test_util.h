// Helpers shared by the tests: scratch directories, raw file bytes, running the CLI.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "graph/ir.h"
#include "runtime/host_tensor.h"

namespace loopvla::test {

// A fresh directory under the system temp dir, removed when the object goes away.
class ScratchDir {
 public:
  ScratchDir();
  ~ScratchDir();
  const std::string& path() const { return path_; }
  std::string file(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

std::string data_path(const std::string& relative);  // under tests/data
void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes);
std::vector<uint8_t> read_bytes(const std::string& path);
std::string read_text(const std::string& path);  // the whole file ("" when it cannot be read)

// A safetensors image: 8-byte length of `header` (as given, no padding), the header, then
// `data_bytes` bytes of filler.
std::vector<uint8_t> safetensors_image(const std::string& header, size_t data_bytes);

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr together
};
// Runs the loopvla binary with `arguments` (a shell-quoted string).
CommandResult run_cli(const std::string& arguments);
// Runs a shell command line.
CommandResult run_command(const std::string& command);

// Inputs for a `small` synth loop model (vocab 1024): 48 seeded prompt tokens, the 8 action and 3
// sufficiency placeholders, the rest completed by complete_inputs.
std::map<std::string, HostTensor> small_loop_inputs(const Graph& g, uint64_t seed);

// max |a - b| over max |a| (f32 tensors of equal size): one number for "within 1e-6 of a".
double max_relative_error(const HostTensor& a, const HostTensor& b);
// n values uniform in [-scale, scale] from a SplitMix64 seeded with `seed`.
std::vector<float> random_values(size_t n, uint64_t seed, float scale = 1.0f);
// Equal sizes and equal bits (NaN payloads and signed zeros included).
bool same_bits(const std::vector<float>& a, const std::vector<float>& b);
// Cosine similarity of two f32 tensors of equal size, in double.
double cosine(const HostTensor& a, const HostTensor& b);

}  // namespace loopvla::test
