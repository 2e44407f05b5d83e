// Logits through the CLI against the logits transformers recorded for each fixture (float64),
// all three sequences, within 1e-5 absolute.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "runtime/io/tensor_io.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

class FixtureLogits : public ::testing::TestWithParam<std::string> {};

TEST_P(FixtureLogits, MatchTransformersWithin1e5) {
  const std::string dir = test::data_path("hf-tiny/" + GetParam());
  const nlohmann::json expected = nlohmann::json::parse(std::ifstream(dir + "/expected_logits.json"));
  test::ScratchDir scratch;
  for (size_t s = 0; s < expected["sequences"].size(); ++s) {
    std::string tokens;
    for (const auto& t : expected["sequences"][s]) tokens += (tokens.empty() ? "" : ",") + std::to_string(t.get<int64_t>());
    for (const char* kernels : {"fast", "reference"}) {
      const std::string out = scratch.file("out.safetensors");
      const auto r = test::run_cli("run " + dir + " --tokens " + tokens + " --kernels " + kernels + " -o " + out);
      ASSERT_EQ(r.exit_code, 0) << r.output;
      const auto outputs = read_tensor_file(out);
      const HostTensor& logits = outputs.at("logits");
      const auto& want = expected["logits"][s];
      ASSERT_EQ(logits.shape, (std::vector<int64_t>{static_cast<int64_t>(want.size()), static_cast<int64_t>(want[0].size())}));
      double worst = 0;
      for (size_t t = 0; t < want.size(); ++t) {
        for (size_t v = 0; v < want[t].size(); ++v) {
          worst = std::max(worst, std::abs(static_cast<double>(logits.f32[t * want[t].size() + v]) - want[t][v].get<double>()));
        }
      }
      EXPECT_LE(worst, 1e-5) << GetParam() << " sequence " << s << " kernels " << kernels;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(HfTiny, FixtureLogits, ::testing::Values("qwen3", "qwen2", "smollm2", "llama_sharded"));

}  // namespace
}  // namespace loopvla
