// The op table: every op named once, attribute schemas enforced by the verifier, and the FLOP and
// parameter counts it drives unchanged by optimization (fusion moves work, never removes it).
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "graph/builder.h"
#include "graph/constants.h"
#include "graph/ops.h"
#include "graph/text_format.h"
#include "graph/verifier.h"
#include "importer/model_loader.h"
#include "passes/flops.h"
#include "passes/parameters.h"
#include "pipeline/convert.h"
#include "pipeline/optimize.h"
#include "pipeline/synth.h"
#include "runtime/error.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

TEST(OpTable, EveryKindHasOneRowAndItsNameParsesBack) {
  for (size_t i = 0; i < static_cast<size_t>(OpKind::kCount); ++i) {
    const auto kind = static_cast<OpKind>(i);
    EXPECT_EQ(op_info(kind).kind, kind);
    EXPECT_EQ(parse_op_kind(op_kind_name(kind)), kind) << op_kind_name(kind);
    EXPECT_LE(op_info(kind).min_operands, op_info(kind).max_operands) << op_kind_name(kind);
  }
  EXPECT_EQ(parse_op_kind("no_such_op"), std::nullopt);
  EXPECT_EQ(op_info(OpKind::kLinear).weight_operand, 1);
  EXPECT_EQ(op_info(OpKind::kGateUpSwiglu).weight_operand, 1);
  EXPECT_EQ(op_info(OpKind::kEmbed).weight_operand, -1) << "a table lookup is not a product";
  EXPECT_EQ(op_info(OpKind::kGateUpSwiglu).flops, FlopRule::kWeightProduct);
  EXPECT_TRUE(op_info(OpKind::kReshape).view);
  EXPECT_TRUE(op_info(OpKind::kSilu).elementwise);
}

// x -> rms_norm -> select_row of a constant stack: ops with a required float, an optional int.
std::string attribute_graph_text() {
  Graph g;
  GraphBuilder b(g);
  const ValueId x = b.input("x", {DType::kF32, {kSeqDim, 4}});
  const ValueId gamma = add_constant(g, "gamma", DType::kF32, {4}, std::make_shared<std::vector<float>>(4, 1.0f));
  const ValueId normed = b.rms_norm(x, gamma, 1e-6, "norm");
  g.outputs().emplace_back("y", normed);
  return print_graph(g);
}

std::string verifier_error(const std::string& text, const std::vector<float>& gamma) {
  Graph g;
  g.add_weight("gamma", WeightRef{DType::kF32, {4}, std::as_bytes(std::span(gamma))});
  try {
    parse_graph(text, g);
    verify_graph(g);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(OpTable, VerifierRejectsMissingWronglyTypedAndUnknownAttributesNamingNodeAndAttribute) {
  const std::vector<float> gamma(4, 1.0f);
  const std::string good = attribute_graph_text();
  ASSERT_EQ(verifier_error(good, gamma), "") << good;
  const std::string eps = "eps = 9.9999999999999995e-07";
  ASSERT_NE(good.find(eps), std::string::npos) << good;
  struct Case {
    std::string to, expected;
  };
  const std::vector<Case> cases = {
      {"mark = \"m\"", "rms_norm 'norm': lacks attribute 'eps'"},
      {"eps = \"tiny\"", "rms_norm 'norm': attribute 'eps' must be a number"},
      {eps + ", colour = 3", "rms_norm 'norm': unknown attribute 'colour'"},
      {eps + ", arena_offset = 1.5", "rms_norm 'norm': attribute 'arena_offset' must be an integer"},
  };
  for (const Case& c : cases) {
    std::string text = good;
    text.replace(text.find(eps), eps.size(), c.to);
    const std::string error = verifier_error(text, gamma);
    EXPECT_NE(error.find("graph verifier: %"), std::string::npos) << c.to << ": " << error;
    EXPECT_NE(error.find(c.expected), std::string::npos) << c.to << ": " << error;
  }
}

TEST(OpTable, SelectRowIndexBaseIsDeclaredAndTyped) {
  Graph g;
  GraphBuilder b(g);
  const ValueId stack = add_constant(g, "stack", DType::kF32, {3, 2}, std::make_shared<std::vector<float>>(6, 0.5f));
  const ValueId it = b.input("iteration", {DType::kI64, {}});
  const ValueId row = b.op(OpKind::kSelectRow, {stack, it}, {{"index_base", int64_t{0}}}, "row");
  g.outputs().emplace_back("row", row);
  EXPECT_NO_THROW(verify_graph(g));
  g.node(row).attrs["index_base"] = std::string("zero");
  try {
    verify_graph(g);
    ADD_FAILURE() << "a string index_base was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("select_row 'row': attribute 'index_base' must be an integer"), std::string::npos) << e.what();
  }
}

// 1 anchor + 1 loop layer x 3 iterations with heads, optimized three ways.
struct OptimizedModels {
  test::ScratchDir dir;
  std::string loop;
  std::vector<std::pair<std::string, std::string>> optimized;  // (label, path)
};

const OptimizedModels& optimized_models() {
  static const OptimizedModels m = [] {
    OptimizedModels out;
    write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 1}, out.dir.file("hf"));
    ConvertOptions c;
    c.spec.anchor_layers = 1;
    c.spec.loop_layers = 1;
    c.spec.iterations = 3;
    out.loop = out.dir.file("loop.safetensors");
    convert_checkpoint(out.dir.file("hf"), out.loop, c);
    for (const char* quantize : {"none", "int8", "int4:g32"}) {
      OptimizeOptions o;
      parse_quantize_flag(quantize, o.quantize);
      const std::string path = out.dir.file(std::string("opt-") + (quantize[3] == ':' ? "int4" : quantize) + ".safetensors");
      optimize_model(out.loop, path, o);
      out.optimized.emplace_back(quantize, path);
    }
    return out;
  }();
  return m;
}

TEST(OpTable, OptimizeKeepsEveryFlopCount) {
  const OptimizedModels& m = optimized_models();
  for (int64_t seq : {40, 256}) {
    const FlopCount before = count_flops(load_graph(m.loop), seq);
    ASSERT_GT(before.loop_layers, 0);
    for (const auto& [label, path] : m.optimized) {
      const FlopCount after = count_flops(load_graph(path), seq);
      EXPECT_EQ(after.anchors, before.anchors) << label << " at " << seq;
      EXPECT_EQ(after.loop_layers, before.loop_layers) << label << " at " << seq;
      EXPECT_EQ(after.heads, before.heads) << label << " at " << seq;
      EXPECT_EQ(after.other, before.other) << label << " at " << seq;
      EXPECT_EQ(after.at_iterations(3), before.at_iterations(3)) << label << " at " << seq;
    }
  }
}

TEST(OpTable, OptimizeKeepsTheLearnedParametersAndCountsConstantsApart) {
  const OptimizedModels& m = optimized_models();
  const ParameterCount before = count_parameters(load_graph(m.loop));
  EXPECT_EQ(before.learned, 169064) << "the tiny loop model's tensors";
  EXPECT_EQ(before.constants, 0);
  EXPECT_EQ(before.quantization_scales, 0);
  for (const auto& [label, path] : m.optimized) {
    const ParameterCount after = count_parameters(load_graph(path));
    EXPECT_EQ(after.learned, before.learned) << label;
    EXPECT_EQ(after.constants, 16576) << label << ": the RoPE cos/sin tables and the loop-index encoding table";
    EXPECT_EQ(after.quantization_scales > 0, label != "none") << label;
  }
  for (const std::string& path : {m.loop, m.optimized[0].second}) {
    const auto r = test::run_cli("inspect --json " + path);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const auto report = nlohmann::json::parse(r.output);
    EXPECT_EQ(report["loop"]["parameters"], 169064) << path;
    EXPECT_EQ(report["parameters"]["learned"], 169064) << path;
  }
}

}  // namespace
}  // namespace loopvla
