// LoopVLA conversion: the identity and unrolling equivalences (bit for bit), heads files, errors.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

#include "interpreter/model_inputs.h"
#include "graph/builder.h"
#include "graph/verifier.h"
#include "importer/checkpoint.h"
#include "pipeline/convert.h"
#include "pipeline/optimize.h"
#include "graph/rewrite.h"
#include "importer/decoder_graph.h"
#include "importer/head_weights.h"
#include "pipeline/inspect.h"
#include "importer/model_loader.h"
#include "pipeline/synth.h"
#include "runtime/io/tensor_io.h"
#include "graph/text_format.h"
#include "runtime/io/safetensors.h"
#include "runtime/error.h"
#include "interpreter/interpreter.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

std::map<std::string, HostTensor> run_model(const Graph& g, std::vector<int64_t> ids) {
  const auto count = static_cast<int64_t>(ids.size());  // before the move: argument order is unspecified
  std::map<std::string, HostTensor> inputs = {{"input_ids", HostTensor::ints({count}, std::move(ids))}};
  complete_inputs(g, inputs);
  return Interpreter(g).run(inputs, {});
}

bool bitwise_equal(const HostTensor& a, const HostTensor& b) {
  return a.shape == b.shape && a.f32.size() == b.f32.size() && std::memcmp(a.f32.data(), b.f32.data(), a.f32.size() * 4) == 0;
}

ConvertOptions no_heads(int64_t anchors, int64_t loop_layers, int64_t iterations) {
  ConvertOptions o;
  o.spec.heads = false;
  o.spec.anchor_layers = anchors;
  o.spec.loop_layers = loop_layers;
  o.spec.iterations = iterations;
  return o;
}

// 1 anchor + 2 loop layers x 3 with heads: the small loop model most tests convert to.
ConvertOptions with_heads(const char* sufficiency_head) {
  ConvertOptions o;
  o.spec.anchor_layers = 1;
  o.spec.loop_layers = 2;
  o.spec.iterations = 3;
  o.spec.sufficiency_head = sufficiency_head;
  return o;
}

// Equivalence 1: loop = all layers after P, N = 1, no heads IS the source decoder.
TEST(ConvertEquivalence, IdentityConversionReproducesTheDecoderBitForBit) {
  test::ScratchDir dir;
  std::vector<std::string> models;
  for (const char* f : {"qwen3", "qwen2", "smollm2", "llama_sharded"}) models.push_back(test::data_path(std::string("hf-tiny/") + f));
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3-vl"), {DType::kBF16, 3}, dir.file("vl"));
  models.push_back(dir.file("vl"));
  const std::vector<int64_t> ids = {1, 5, 2, 7, 3, 9, 4, 0, 6, 8};
  for (const auto& model : models) {
    const int64_t layers = open_hf_checkpoint(model).config.decoder.num_layers;
    const auto want = run_model(load_graph(model), ids).at("hidden_states");
    for (int64_t anchors = 0; anchors < layers; ++anchors) {
      const std::string out = dir.file("identity.safetensors");
      convert_checkpoint(model, out, no_heads(anchors, layers - anchors, 1));
      const auto got = run_model(load_graph(out), ids).at("hidden_states");
      EXPECT_TRUE(bitwise_equal(got, want)) << model << " anchors " << anchors;
    }
  }
}

// Equivalence 2: L layers x N iterations == P + L*N explicit layer applications, built here
// independently with the decoder's own layer builder.
TEST(ConvertEquivalence, LoopEqualsTheUnrolledStackBitForBit) {
  test::ScratchDir dir;
  const ModelConfig config = synth_preset_config("tiny", "qwen3");
  write_synthetic_checkpoint(config, {DType::kF32, 5}, dir.file("hf"));
  const int64_t anchors = 1, loop_layers = 2, iterations = 3;
  convert_checkpoint(dir.file("hf"), dir.file("loop.safetensors"), no_heads(anchors, loop_layers, iterations));

  auto ckpt = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(dir.file("hf")));
  Graph unrolled;
  unrolled.set_seq_bound(64);
  add_checkpoint_weights(unrolled, *ckpt);
  GraphBuilder b(unrolled);
  const DecoderConfig& c = ckpt->config.decoder;
  const ValueId ids = b.input("input_ids", {DType::kI64, {kSeqDim}});
  const ValueId positions = b.input("position_ids", {DType::kI64, {kSeqDim}});
  ValueId h = b.embed(b.weight("model.embed_tokens.weight"), ids, "embed");
  std::vector<int64_t> schedule = {0};
  for (int64_t n = 0; n < iterations; ++n) {
    for (int64_t l = anchors; l < anchors + loop_layers; ++l) schedule.push_back(l);
  }
  for (size_t i = 0; i < schedule.size(); ++i) h = build_decoder_layer(b, c, schedule[i], h, positions, "step." + std::to_string(i));
  unrolled.outputs().emplace_back("hidden_states", b.rms_norm(h, b.weight("model.norm.weight"), c.rms_norm_eps, "final_norm"));
  unrolled.keep_alive(ckpt);
  verify_graph(unrolled);

  const std::vector<int64_t> tokens = {3, 1, 4, 1, 5, 9, 2, 6, 5, 3, 5, 8};
  const auto want = run_model(unrolled, tokens).at("hidden_states");
  const auto got = run_model(load_graph(dir.file("loop.safetensors")), tokens).at("hidden_states");
  EXPECT_TRUE(bitwise_equal(got, want));
  EXPECT_EQ(schedule.size(), 7u);  // 1 anchor + 2 x 3
}

TEST(Convert, LoopFileHoldsOnlyRetainedLayersAndDocumentsItself) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 5}, dir.file("hf"));
  ConvertOptions o;
  o.spec.anchor_layers = 1;
  o.spec.loop_layers = 2;
  o.spec.iterations = 4;
  const auto config = convert_checkpoint(dir.file("hf"), dir.file("m.safetensors"), o);
  const Graph g = load_graph(dir.file("m.safetensors"));
  EXPECT_NE(g.find_weight("model.layers.2.mlp.up_proj.weight"), nullptr);
  EXPECT_EQ(g.find_weight("model.layers.3.mlp.up_proj.weight"), nullptr) << "truncated layers are gone";
  EXPECT_NE(g.find_weight("heads.sufficiency.layers.1.q_proj.weight"), nullptr);
  EXPECT_FALSE(config["heads_trained"].get<bool>());
  const auto report = inspect_path(dir.file("m.safetensors"), {});
  EXPECT_EQ(report["loop"]["source_layers"], 4);
  EXPECT_EQ(report["loop"]["retained_layers"], 3);
  // FLOPs: the source runs 4 layers; one iteration runs 1 + 2 layers + heads; each iteration adds 2 layers + heads.
  const auto& f = report["loop"]["flops"];
  const double per_iteration = (f["loop_4_iterations"].get<double>() - f["loop_1_iteration"].get<double>()) / 3.0;
  const double per_layer = (per_iteration - f["heads_per_iteration"].get<double>()) / 2.0;
  EXPECT_GT(f["heads_per_iteration"].get<double>(), 0.0);
  EXPECT_NEAR(f["source"].get<double>(), 4 * per_layer, 1e-9 * f["source"].get<double>());
  EXPECT_NEAR(f["loop_1_iteration"].get<double>(), 3 * per_layer + f["heads_per_iteration"].get<double>(), 1e-9 * f["source"].get<double>());
}

TEST(Convert, TrainedHeadsAreTakenByNameAndChecked) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "llama"), {DType::kF32, 2}, dir.file("hf"));
  ConvertOptions o;
  o.spec.anchor_layers = 1;
  o.spec.loop_layers = 1;
  o.spec.iterations = 2;
  o.spec.sufficiency_head = "mlp";
  const auto heads = init_head_weights(o.spec, 64, 99);
  write_tensor_file(dir.file("heads.safetensors"), heads->tensors);
  o.heads_path = dir.file("heads.safetensors");
  const auto config = convert_checkpoint(dir.file("hf"), dir.file("m.safetensors"), o);
  EXPECT_TRUE(config["heads_trained"].get<bool>());

  auto expect_error = [&](std::map<std::string, HostTensor> tensors, const std::string& expected) {
    write_tensor_file(dir.file("bad.safetensors"), tensors);
    o.heads_path = dir.file("bad.safetensors");
    try {
      convert_checkpoint(dir.file("hf"), dir.file("out.safetensors"), o);
      ADD_FAILURE() << "accepted heads: " << expected;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
    EXPECT_FALSE(std::filesystem::exists(dir.file("out.safetensors")));
  };
  auto missing = heads->tensors;
  missing.erase("heads.action.out_proj.weight");
  expect_error(missing, "missing head tensor 'heads.action.out_proj.weight'");
  auto extra = heads->tensors;
  extra["heads.extra"] = HostTensor::floats({1}, {0.0f});
  expect_error(extra, "unexpected tensor 'heads.extra'");
  auto misshaped = heads->tensors;
  misshaped["tokens.action"] = HostTensor::floats({7, 64}, std::vector<float>(7 * 64));
  expect_error(misshaped, "'tokens.action' has shape [7, 64] but the conversion needs [8, 64]");
  auto nan = heads->tensors;
  nan["heads.sufficiency.fc2.bias"] = HostTensor::floats({1}, {std::numeric_limits<float>::quiet_NaN()});
  expect_error(nan, "'heads.sufficiency.fc2.bias' holds a NaN");
}

// Seeded heads are generated while the file is written (never held); the values written must be
// the documented initialization, i.e. what init_head_weights materializes, bit for bit.
TEST(Convert, StreamedSeededHeadsAreTheDocumentedInitialization) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 2}, dir.file("hf"));
  for (const char* head : {"mlp", "cross_attention"}) {
    ConvertOptions o = with_heads(head);
    o.seed = 1234;
    const auto config = convert_checkpoint(dir.file("hf"), dir.file("m.safetensors"), o);
    EXPECT_FALSE(config["heads_trained"].get<bool>());
    EXPECT_EQ(config["heads_origin"], "seed=1234");
    const auto written = read_tensor_file(dir.file("m.safetensors"));
    const auto expected = init_head_weights(o.spec, 64, 1234);
    ASSERT_FALSE(expected->tensors.empty());
    for (const auto& [name, want] : expected->tensors) {
      ASSERT_TRUE(written.count(name)) << name;
      EXPECT_TRUE(bitwise_equal(written.at(name), want)) << head << ": " << name;
    }
  }
}

TEST(Convert, BadCombinationsAreNamedErrorsWithoutOutput) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 1}, dir.file("hf"));
  const std::string base = "convert " + dir.file("hf") + " -o " + dir.file("m.safetensors") + " ";
  struct Case {
    std::string flags, expected;
  };
  for (const Case& c : std::vector<Case>{
           {"--anchor-layers 3 --loop-layers 2", "exceeds the source's 4 decoder layers"},
           {"--iterations 0", "--iterations must be at least 1"},
           {"--anchor-layers 1 --loop-layers 0", "--loop-layers must be at least 1"},
           {"--recipe adaptive:1.5", "θ must be in (0, 1]"},
           {"--recipe adaptive:0", "θ must be in (0, 1]"},
           {"--recipe fixed:9", "k must be within 1..8"},
           {"--chunk 6", "--chunk 6 must equal --action-tokens 8"},
           {"--sufficiency-head lstm", "--sufficiency-head must be cross_attention or mlp"},
           {"--mask full", "--mask must be structured or causal"},
           {"--action-token-ids 999", "outside the vocabulary of 256"},
           {"--action-token-ids 5 --sufficiency-token-ids 5", "both an action and a sufficiency placeholder"},
           {"--visual-tokens 4", "needs a model with an image token id"},
           {"--heads /nonexistent.safetensors", "/nonexistent.safetensors: cannot open"},
           {"--no-heads --heads x.safetensors", "contradict"},
       }) {
    const bool sets_layers = c.flags.find("--anchor-layers") != std::string::npos;
    const auto r = test::run_cli(base + (sets_layers ? "" : "--anchor-layers 1 --loop-layers 2 ") + c.flags);
    EXPECT_EQ(r.exit_code, 2) << c.flags << ": " << r.output;
    EXPECT_NE(r.output.find(c.expected), std::string::npos) << c.flags << ": " << r.output;
    EXPECT_FALSE(std::filesystem::exists(dir.file("m.safetensors"))) << c.flags;
  }
  EXPECT_EQ(test::run_cli("convert " + test::data_path("hf-tiny/mistral") + " -o " + dir.file("m.safetensors")).exit_code, 2);
}

TEST(Convert, PlaceholderCountMismatchIsARunError) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3"), {DType::kBF16, 1}, dir.file("hf"));
  ASSERT_EQ(test::run_cli("convert " + dir.file("hf") + " -o " + dir.file("m.safetensors") + " --anchor-layers 1 --loop-layers 1 --iterations 2").exit_code, 0);
  const auto r = test::run_cli("run " + dir.file("m.safetensors") + " --tokens 1,2,3,254,254,255,255,255 -o " + dir.file("o.safetensors"));
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.output.find("input_ids hold 2 tokens with id 254"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("needs exactly 8"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

// Every graph the conversion and optimization write round-trips through its text form: loop-form
// files of both sufficiency heads, and each optimized (fused, folded, planned; f32, int8, int4).
TEST(Convert, LoopAndOptimizedGraphsRoundTripThroughText) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3-vl"), {DType::kBF16, 5}, dir.file("hf"));
  auto expect_round_trip = [](const std::string& path) {
    const SafetensorsFile file(path);
    const std::string text = file.metadata().at("loopvla.graph");
    Graph g = load_graph(path);
    EXPECT_EQ(print_graph(g), text) << path;
    return g;
  };
  for (const char* head : {"cross_attention", "mlp"}) {
    ConvertOptions o = with_heads(head);
    o.spec.visual_tokens = 4;
    const std::string path = dir.file(std::string(head) + ".safetensors");
    convert_checkpoint(dir.file("hf"), path, o);
    expect_round_trip(path);
    for (const std::string quantize : {"none", "int8", "int4:g32"}) {
      OptimizeOptions opt;
      parse_quantize_flag(quantize, opt.quantize);
      const std::string optimized = dir.file(std::string(head) + "-" + quantize.substr(0, 4) + ".safetensors");
      const auto optimized_config = optimize_model(path, optimized, opt);
      const Graph g = expect_round_trip(optimized);
      // It is an optimized graph: fused projections and norms, folded tables (the memory plan is a
      // report in loopvla.config, not part of the IR: codegen plans at its own bound).
      std::map<OpKind, int> kinds;
      int rope_with_tables = 0;
      for_each_node(g, [&](ValueId id) {
        ++kinds[g.node(id).kind];
        rope_with_tables += g.node(id).kind == OpKind::kRope && g.node(id).operands.size() == 4;
      });
      EXPECT_GT(kinds[OpKind::kGateUpSwiglu], 0) << optimized;
      EXPECT_GT(kinds[OpKind::kSliceCols], 0) << optimized << ": q/k/v slices of the fused projection";
      EXPECT_GT(kinds[OpKind::kAddRmsNorm], 0) << optimized;
      EXPECT_GT(rope_with_tables, 0) << optimized << ": RoPE reads folded cos/sin tables";
      EXPECT_EQ(kinds[OpKind::kLoopIndexEncoding], 0) << optimized << ": folded into a table (where a head has one)";
      EXPECT_EQ(kinds[OpKind::kDequantize] > 0, quantize != "none") << optimized;
      EXPECT_GT(optimized_config.at("optimize").at("memory_plan").at("arena_bytes").get<int64_t>(), 0) << optimized;
    }
  }
}

}  // namespace
}  // namespace loopvla
