// A StarVLA policy in a generated runtime (tests/codegen/build_projects.sh builds WORK/starvla-rt
// from a tiny LoopOFT run, L=3, N=8, converted with `loopvla convert` and built from the model file
// alone): `policy --image --instruction` writes what `loopvla run` writes for the same files, bit
// for bit; `policy --serve 0` answers an authors'-style client with the same numbers
// (tests/serve/check_generated_server.py); bad input is a named error with no output.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "runtime/io/tensor_io.h"
#include "test_util.h"

namespace loopvla {
namespace {

namespace fs = std::filesystem;
using test::read_text;
using test::run_cli;
using test::run_command;

const char* kInstruction = "put both the alphabet soup and the tomato sauce in the basket";

std::string work(const std::string& name) { return std::string(LOOPVLA_CODEGEN_WORK) + "/" + name; }
std::string program() { return work("starvla-rt/build/policy"); }
std::string images() { return " --image " + work("starvla/images/primary.png") + " --image " + work("starvla/images/wrist.png"); }

// `loopvla run`'s output for the fixture's frames and instruction (written once per test binary).
const std::string& run_output() {
  static const std::string path = [] {
    const std::string out = work("starvla-loopvla-run.safetensors");
    const auto r = run_cli("run " + work("starvla-policy.safetensors") + images() + " --instruction '" + kInstruction + "' -o " + out);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return out;
  }();
  return path;
}

TEST(CodegenStarvla, ProjectCarriesTokenizerAndFrameDefaults) {
  const std::string header = read_text(work("starvla-rt/policy.h"));
  EXPECT_NE(header.find("#define POLICY_HAS_INSTRUCTION 1"), std::string::npos) << header;
  EXPECT_NE(header.find("#define POLICY_HAS_ACTION_STATISTICS 1"), std::string::npos);
  EXPECT_NE(header.find("#define POLICY_VIEWS 2 "), std::string::npos) << "views from loopvla.config starvla.frame";
  EXPECT_NE(header.find("#define POLICY_FRAME_HEIGHT 224"), std::string::npos);
  EXPECT_NE(header.find("#define POLICY_FRAME_WIDTH 224"), std::string::npos);
  EXPECT_EQ(read_text(work("starvla-rt/tokenizer.json")), read_text(work("starvla/base/tokenizer.json"))) << "the model file's asset, verbatim";
  const std::string rule = read_text(work("starvla-rt/instruction.cpp"));
  EXPECT_NE(rule.find("r.prompt.image_pads = {64, 64};"), std::string::npos) << rule;  // 224 -> 256: 16x16 patches, merge 2
  EXPECT_NE(rule.find("r.prompt.sufficiency.ids = {140000, 140001, 140002};"), std::string::npos);
  EXPECT_NE(rule.find("Your task is {instruction}."), std::string::npos);
}

TEST(CodegenStarvla, ImageInstructionEqualsLoopvlaRunBitForBit) {
  const std::string out = work("starvla-policy-out.safetensors");
  const auto r = run_command(program() + images() + " --instruction '" + kInstruction + "' -o " + out);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto ours = read_tensor_file(out);
  const auto want = read_tensor_file(run_output());
  for (const char* name : {"input_ids", "halting_s", "halting_p", "remaining", "iterations_run", "selected_iteration", "actions", "action",
                           "normalized_actions", "unnormalized_actions"}) {
    ASSERT_TRUE(ours.count(name)) << name;
  }
  ASSERT_EQ(ours.size(), want.size());
  for (const auto& [name, t] : want) {
    ASSERT_TRUE(ours.count(name)) << name;
    const HostTensor& o = ours.at(name);
    EXPECT_EQ(o.shape, t.shape) << name;
    EXPECT_EQ(o.i64, t.i64) << name;
    EXPECT_TRUE(test::same_bits(o.f32, t.f32)) << name << ": max relative " << test::max_relative_error(o, t);
  }
  EXPECT_EQ(want.at("input_ids").shape[0], 208) << "the LIBERO prompt: 205 ids with 2 x 64 image pads, then 140000-140002";
  EXPECT_EQ(want.at("iterations_run").i64[0], 2) << "stop threshold 0.2 halts early";
}

TEST(CodegenStarvla, ServedActionsEqualLoopvlaRun) {
  const std::string script = std::string(LOOPVLA_SOURCE_DIR) + "/tests/serve/check_generated_server.py";
  const auto r = run_command("timeout 300 /usr/bin/python3 " + script + " --policy " + program() + " --run-output " + run_output() + images() +
                             " --instruction '" + kInstruction + "'");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("check_generated_server: all passed"), std::string::npos) << r.output;
}

// Exit 2, the message naming what is wrong, no output file.
void expect_named_error(const std::string& arguments, const std::string& needle) {
  const std::string out = work("starvla-bad-out.safetensors");
  fs::remove(out);
  const auto r = run_command(program() + " " + arguments + " -o " + out);
  EXPECT_EQ(r.exit_code, 2) << arguments << "\n" << r.output;
  EXPECT_NE(r.output.find(needle), std::string::npos) << arguments << "\n" << r.output;
  EXPECT_FALSE(fs::exists(out)) << arguments;
}

TEST(CodegenStarvla, BadInputsAreNamedErrors) {
  const std::string primary = work("starvla/images/primary.png");
  expect_named_error("--image " + primary + " --instruction 'pick'", "takes 2 --image");
  expect_named_error("--image " + primary + " --image " + work("starvla/base/tokenizer.json") + " --instruction 'pick'", "not a PNG or JPEG");
  expect_named_error(images() + " --instruction \"$(printf 'bad \\377 utf-8')\"", "UTF-8");
  expect_named_error(images(), "--instruction");
  expect_named_error("--serve 0", "--serve takes no");
  // A frame of another size: the runtime was compiled for 224x224.
  const auto small = run_command("cd " + work("") + " && /usr/bin/python3 -c \"import sys; sys.path.insert(0, '" + std::string(LOOPVLA_SOURCE_DIR) +
                                 "/tests/reference'); import numpy as np, png_np; png_np.write('starvla-small.png', np.zeros((100, 120, 3), np.uint8))\"");
  ASSERT_EQ(small.exit_code, 0) << small.output;
  expect_named_error("--image " + primary + " --image " + work("starvla-small.png") + " --instruction 'pick'", "120x100");
}

}  // namespace
}  // namespace loopvla
