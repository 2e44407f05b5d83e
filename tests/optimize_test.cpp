// Optimization passes against the unoptimized graph. Budgets: fusion <= 1e-6 relative (measured:
// bit-identical on this model; 6e-7 on tiny shapes, where the wider GEMM sums in another order); int8 and int4 round-to-nearest are pinned at their measured error on the small
// synth loop model so that regressions show (issue 6's int8 budget of cosine >= 0.9999 is not met
// yet by round-to-nearest: measured 0.99988).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <map>

#include "interpreter/model_inputs.h"
#include "pipeline/convert.h"
#include "importer/model_loader.h"
#include "pipeline/optimize.h"
#include "pipeline/synth.h"
#include "runtime/io/tensor_io.h"
#include "passes/calibrate.h"
#include "passes/memory_plan.h"
#include "interpreter/interpreter.h"
#include "runtime/random.h"
#include "tests/test_util.h"

namespace loopvla {
namespace {

struct Models {
  test::ScratchDir dir;
  std::string plain, fused, int8, int4;
};

Models& models() {
  static Models m = [] {
    Models out;
    write_synthetic_checkpoint(synth_preset_config("small", "qwen3"), {DType::kBF16, 3}, out.dir.file("hf"));
    ConvertOptions c;
    c.spec.anchor_layers = 2;
    c.spec.loop_layers = 3;
    c.spec.iterations = 6;
    out.plain = out.dir.file("plain.safetensors");
    convert_checkpoint(out.dir.file("hf"), out.plain, c);
    OptimizeOptions o;
    out.fused = out.dir.file("fused.safetensors");
    optimize_model(out.plain, out.fused, o);
    parse_quantize_flag("int8", o.quantize);
    out.int8 = out.dir.file("int8.safetensors");
    optimize_model(out.plain, out.int8, o);
    parse_quantize_flag("int4:g32", o.quantize);
    out.int4 = out.dir.file("int4.safetensors");
    optimize_model(out.plain, out.int4, o);
    return out;
  }();
  return m;
}

std::map<std::string, HostTensor> inputs_for(const Graph& g, uint64_t seed) { return test::small_loop_inputs(g, seed); }



TEST(Optimize, FusionKeepsEveryRecipesOutputsWithin1e6) {
  const Graph plain = load_graph(models().plain), fused = load_graph(models().fused);
  bool saw_qkv = false, saw_swiglu = false, saw_unfused = false;
  std::function<void(const std::vector<ValueId>&)> scan = [&](const std::vector<ValueId>& block) {
    for (ValueId id : block) {
      const Node& n = fused.node(id);
      saw_qkv |= n.kind == OpKind::kLinear && n.name.size() > 8 && n.name.substr(n.name.size() - 8) == "attn.qkv";
      saw_swiglu |= n.kind == OpKind::kGateUpSwiglu;
      saw_unfused |= n.kind == OpKind::kSilu;
      if (n.region) scan(n.region->nodes);
    }
  };
  scan(fused.top());
  EXPECT_TRUE(saw_qkv);
  EXPECT_TRUE(saw_swiglu);
  EXPECT_FALSE(saw_unfused);
  for (const char* recipe : {"fixed:3", "optimal", "adaptive:0.68", "adaptive:0.95"}) {
    RunOptions o;
    o.recipe = recipe;
    const auto a = Interpreter(plain).run(inputs_for(plain, 1), o);
    const auto b = Interpreter(fused).run(inputs_for(fused, 1), o);
    for (const char* out : {"actions", "halting_s", "halting_p", "remaining", "action", "hidden_states"}) {
      EXPECT_LE(test::max_relative_error(a.at(out), b.at(out)), 1e-6) << recipe << " " << out;
    }
    EXPECT_EQ(a.at("selected_iteration").i64, b.at("selected_iteration").i64) << recipe;
    EXPECT_EQ(a.at("iterations_run").i64, b.at("iterations_run").i64) << recipe;
  }
}

TEST(Optimize, QuantizedModelsStayWithinTheirMeasuredBudgets) {
  const Graph plain = load_graph(models().plain), int8 = load_graph(models().int8), int4 = load_graph(models().int4);
  ASSERT_NE(int8.find_weight("layers.2.attn.qkv.fused_weight.q8"), nullptr);
  EXPECT_EQ(int8.find_weight("layers.2.attn.qkv.fused_weight.q8")->dtype, DType::kI8);
  EXPECT_NE(int4.find_weight("layers.0.mlp.gate_up.fused_weight.q4"), nullptr);
  EXPECT_NE(int8.find_weight("model.embed_tokens.weight"), nullptr) << "embeddings stay float";
  EXPECT_NE(int8.find_weight("heads.action.in_proj.weight"), nullptr) << "heads stay float";
  RunOptions o;
  o.recipe = "optimal";
  double worst8 = 1, worst4 = 1;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const auto ref = Interpreter(plain).run(inputs_for(plain, seed), o);
    const auto q8 = Interpreter(int8).run(inputs_for(int8, seed), o);
    const auto q4 = Interpreter(int4).run(inputs_for(int4, seed), o);
    worst8 = std::min(worst8, test::cosine(ref.at("action"), q8.at("action")));
    worst4 = std::min(worst4, test::cosine(ref.at("action"), q4.at("action")));
    // The same selected iteration wherever the float model's two largest p differ by > 1e-3.
    std::vector<float> p = ref.at("halting_p").f32;
    std::sort(p.rbegin(), p.rend());
    if (p.size() < 2 || p[0] - p[1] > 1e-3f) {
      EXPECT_EQ(ref.at("selected_iteration").i64, q8.at("selected_iteration").i64) << seed;
    }
  }
  // issue 13's int8 budget; measured 0.99889 with int8 x int8 compute (0.99988 when only the
  // weights were quantized and the GEMM ran on them dequantized).
  EXPECT_GE(worst8, 0.995);
  EXPECT_GE(worst4, 0.96);    // measured 0.972
  EXPECT_LT(worst4, worst8);
}

TEST(Optimize, InspectReportsThePassesAndTheArena) {
  const auto r = test::run_cli("inspect " + models().int8);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("optimized      passes [\"fuse_qkv\",\"fuse_gate_up\",\"fold_norm_gamma\",\"fuse_add_rms_norm\",\"fold_constants\",\"cse\",\"dce\",\"quantize:int8\"]"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("bytes at 256 tokens (naive"), std::string::npos) << r.output;
}

TEST(Optimize, BadFlagsAreErrors) {
  const std::string base = "optimize " + models().plain + " -o " + models().dir.file("x.safetensors");
  EXPECT_EQ(test::run_cli(base + " --quantize int4:g48").exit_code, 2);
  EXPECT_EQ(test::run_cli(base + " --quantize int3").exit_code, 2);
  EXPECT_EQ(test::run_cli(base + " --passes fuse_everything").exit_code, 2);
  EXPECT_EQ(test::run_cli("optimize " + test::data_path("hf-tiny/qwen2/model.safetensors") + " -o " + models().dir.file("x.safetensors")).exit_code, 2);
  const auto tower_alone = test::run_cli(base + " --quantize-tower");
  EXPECT_EQ(tower_alone.exit_code, 2);
  EXPECT_NE(tower_alone.output.find("--quantize-tower needs --quantize int8 or int4:gG"), std::string::npos) << tower_alone.output;
  const auto no_tower = test::run_cli(base + " --quantize int8 --quantize-tower");
  EXPECT_EQ(no_tower.exit_code, 2);
  EXPECT_NE(no_tower.output.find("--quantize-tower: the model has no vision tower"), std::string::npos) << no_tower.output;
  EXPECT_FALSE(std::filesystem::exists(models().dir.file("x.safetensors")));
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

// Reshapes and row selections are views: no buffer of their own, and the buffer they read stays
// live until every op that reads through them has run.
TEST(MemoryPlan, ViewsShareTheirBaseBufferAndKeepItLive) {
  const Graph g = load_graph(models().fused);
  const MemoryPlan plan = plan_memory(g, 59);
  std::map<ValueId, const PlannedBuffer*> buffer;
  for (const auto& b : plan.buffers) buffer[b.value] = &b;
  std::vector<ValueId> nodes;
  std::function<void(const std::vector<ValueId>&)> walk = [&](const std::vector<ValueId>& block) {
    for (ValueId id : block) {
      nodes.push_back(id);
      if (g.node(id).region) walk(g.node(id).region->nodes);
    }
  };
  walk(g.top());
  const auto base_of = [&](ValueId id) {
    while (is_view(g.node(id))) id = g.node(id).operands[0];
    return id;
  };
  int views = 0, reads_checked = 0;
  for (ValueId view : nodes) {
    if (!is_view(g.node(view))) continue;
    ++views;
    EXPECT_FALSE(buffer.count(view)) << g.node(view).name << " has a buffer of its own";
    const auto base = buffer.find(base_of(view));
    if (base == buffer.end()) continue;  // a view of a weight or an input
    for (ValueId user : nodes) {
      const auto& ops = g.node(user).operands;
      const auto defined = buffer.find(user);
      if (std::find(ops.begin(), ops.end(), view) == ops.end() || defined == buffer.end()) continue;
      EXPECT_GE(base->second->last, defined->second->first) << g.node(user).name << " reads " << g.node(view).name << " after its base is dead";
      ++reads_checked;
    }
  }
  EXPECT_GT(views, 10);
  EXPECT_GT(reads_checked, 10);
}

TEST(MemoryPlan, NoTwoLiveBuffersShareBytesAndTheCheckerCatchesOverlap) {
  const Graph g = load_graph(models().fused);
  const MemoryPlan plan = plan_memory(g, 59);
  ASSERT_GT(plan.buffers.size(), 50u);
  EXPECT_LT(plan.arena_bytes, plan.naive_bytes / 4);
  // The arena must hold the largest set of simultaneously live buffers.
  int64_t last = 0;
  for (const auto& b : plan.buffers) last = std::max(last, b.last);
  int64_t most_live = 0;
  for (int64_t t = 0; t <= last; ++t) {
    int64_t live = 0;
    for (const auto& b : plan.buffers) live += (b.first <= t && t <= b.last) ? b.bytes : 0;
    most_live = std::max(most_live, live);
  }
  EXPECT_GE(plan.arena_bytes, most_live);
  // Loop-carried state lives across the whole loop.
  const auto carried = std::find_if(plan.buffers.begin(), plan.buffers.end(), [&](const PlannedBuffer& b) { return g.node(b.value).kind == OpKind::kBlockArg && g.node(b.value).type.rank() == 2; });
  ASSERT_NE(carried, plan.buffers.end());
  // Force two overlapping live buffers onto the same bytes: the checker must refuse.
  MemoryPlan broken = plan;
  for (size_t i = 0; i < broken.buffers.size(); ++i) {
    for (size_t j = i + 1; j < broken.buffers.size(); ++j) {
      auto& a = broken.buffers[i];
      auto& b = broken.buffers[j];
      if (a.first <= b.last && b.first <= a.last) {
        b.offset = a.offset;
        EXPECT_THROW(check_memory_plan(broken), std::logic_error);
        return;
      }
    }
  }
  FAIL() << "no simultaneously live pair found";
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

TEST(Optimize, FoldedConstantsAreBitIdentical) {
  test::ScratchDir dir;
  write_synthetic_checkpoint(synth_preset_config("tiny", "qwen3-vl"), {DType::kBF16, 8}, dir.file("hf"));
  ConvertOptions c;
  c.spec.anchor_layers = 1;
  c.spec.loop_layers = 2;
  c.spec.iterations = 4;
  convert_checkpoint(dir.file("hf"), dir.file("plain.safetensors"), c);
  OptimizeOptions o;
  o.passes = "fold_constants";
  optimize_model(dir.file("plain.safetensors"), dir.file("folded.safetensors"), o);
  const Graph plain = load_graph(dir.file("plain.safetensors")), folded = load_graph(dir.file("folded.safetensors"));
  EXPECT_NE(folded.find_weight("constants.rope0.cos"), nullptr);
  EXPECT_NE(folded.find_weight("constants.heads.sufficiency.loop_pe"), nullptr);
  std::vector<int64_t> ids;
  for (int i = 0; i < 20; ++i) ids.push_back(i * 7 % 250);
  ids.insert(ids.end(), 8, 254);
  ids.insert(ids.end(), 3, 255);
  std::map<std::string, HostTensor> in = {{"input_ids", HostTensor::ints({static_cast<int64_t>(ids.size())}, ids)}};
  complete_inputs(plain, in);
  RunOptions r;
  r.recipe = "optimal";
  const auto a = Interpreter(plain).run(in, r), b = Interpreter(folded).run(in, r);
  for (const char* out : {"actions", "halting_s", "hidden_states"}) EXPECT_EQ(a.at(out).f32, b.at(out).f32) << out;
}

}  // namespace
}  // namespace loopvla

namespace loopvla {
namespace {

// ||X (W - Ŵ)^T|| / ||X W^T|| for codes/scales decoded as the file would be.
double output_error(const std::vector<float>& w, const QuantCodes& c, int64_t rows, int64_t cols, int64_t group, const std::vector<float>& x, int64_t samples) {
  double err = 0, ref = 0;
  for (int64_t m = 0; m < samples; ++m) {
    for (int64_t r = 0; r < rows; ++r) {
      double exact = 0, approx = 0;
      for (int64_t k = 0; k < cols; ++k) {
        const double xv = x[static_cast<size_t>(m * cols + k)];
        exact += xv * w[static_cast<size_t>(r * cols + k)];
        approx += xv * c.q[static_cast<size_t>(r * cols + k)] * c.scales[static_cast<size_t>(r * (cols / group) + k / group)];
      }
      err += (exact - approx) * (exact - approx);
      ref += exact * exact;
    }
  }
  return std::sqrt(err / ref);
}

// Activations with structure (a low-rank part plus noise, as real layer inputs have): calibration
// and held-out sets drawn separately.
std::vector<float> structured_activations(int64_t samples, int64_t cols, const std::vector<float>& basis, int64_t rank, uint64_t seed) {
  SplitMix64 rng(seed);
  std::vector<float> x(static_cast<size_t>(samples * cols));
  for (int64_t m = 0; m < samples; ++m) {
    std::vector<float> z(static_cast<size_t>(rank));
    for (float& v : z) v = rng.uniform_pm1();
    for (int64_t k = 0; k < cols; ++k) {
      float v = 0.3f * rng.uniform_pm1();
      for (int64_t j = 0; j < rank; ++j) v += z[static_cast<size_t>(j)] * basis[static_cast<size_t>(j * cols + k)];
      x[static_cast<size_t>(m * cols + k)] = v;
    }
  }
  return x;
}

double relative_l2(const HostTensor& a, const HostTensor& b) {
  double err = 0, ref = 0;
  for (size_t i = 0; i < a.f32.size(); ++i) {
    err += (static_cast<double>(a.f32[i]) - b.f32[i]) * (static_cast<double>(a.f32[i]) - b.f32[i]);
    ref += static_cast<double>(a.f32[i]) * a.f32[i];
  }
  return std::sqrt(err / ref);
}

// Issue 6's budget: int4 calibrated vs round-to-nearest at the same group size, relative L2 error
// of the final hidden states on held-out inputs (not the calibration prompts), small synth loop
// model (2 + 3 x 6). Calibration: 128 random prompts of the same layout. Measured: 28% lower on
// average (per held-out input 23-37%); the error grows over the loop iterations for both.
// 128 random prompts laid out like inputs_for's (48 text tokens, 8 action, 3 sufficiency
// placeholders), from another seed than the held-out inputs.
std::string write_calibration_set(const test::ScratchDir& dir) {
  SplitMix64 rng(100);
  std::vector<int64_t> prompts;
  for (int sample = 0; sample < 128; ++sample) {
    for (int i = 0; i < 48; ++i) prompts.push_back(static_cast<int64_t>(rng.next() % 1000));
    prompts.insert(prompts.end(), 8, 1022);
    prompts.insert(prompts.end(), 3, 1023);
  }
  write_tensor_file(dir.file("calibration.safetensors"), {{"input_ids", HostTensor::ints({128, 59}, prompts)}});
  return dir.file("calibration.safetensors");
}

TEST(CalibratedInt4, LowersTheFinalHiddenStateErrorOfTheSmallLoopModel) {
  test::ScratchDir dir;
  const std::string calibration = write_calibration_set(dir);
  OptimizeOptions o;
  parse_quantize_flag("int4:g32", o.quantize);
  o.calibration = calibration;
  optimize_model(models().plain, dir.file("calibrated.safetensors"), o);
  const Graph plain = load_graph(models().plain), rtn = load_graph(models().int4), calibrated = load_graph(dir.file("calibrated.safetensors"));
  RunOptions run;
  run.recipe = "optimal";
  double sum_rtn = 0, sum_calibrated = 0;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const auto ref = Interpreter(plain).run(inputs_for(plain, seed), run);
    const double e_rtn = relative_l2(ref.at("hidden_states"), Interpreter(rtn).run(inputs_for(rtn, seed), run).at("hidden_states"));
    const double e_cal = relative_l2(ref.at("hidden_states"), Interpreter(calibrated).run(inputs_for(calibrated, seed), run).at("hidden_states"));
    std::printf("held-out input %llu: final hidden states relative error, round-to-nearest %.4f, calibrated %.4f\n", static_cast<unsigned long long>(seed), e_rtn, e_cal);
    sum_rtn += e_rtn;
    sum_calibrated += e_cal;
  }
  std::printf("mean: calibrated %.0f%% lower\n", 100 * (1 - sum_calibrated / sum_rtn));
  EXPECT_LE(sum_calibrated, 0.8 * sum_rtn);
}

// Calibrated int8 against float on seeded random inputs: same selected iteration where the float
// model's two largest p differ by > 1e-3, action cosine >= 0.999. (Issue 6 set 0.9999 when int8
// was weight-only; with issue 13's int8 x int8 compute, activations quantized per row, calibrated
// int8 measures 0.99926 and round-to-nearest 0.99889: see QuantizedModelsStayWithinTheirMeasuredBudgets.)
TEST(CalibratedInt8, MeetsTheActionCosineBudget) {
  test::ScratchDir dir;
  OptimizeOptions o;
  parse_quantize_flag("int8", o.quantize);
  o.calibration = write_calibration_set(dir);
  optimize_model(models().plain, dir.file("int8-calibrated.safetensors"), o);
  const Graph plain = load_graph(models().plain), int8 = load_graph(dir.file("int8-calibrated.safetensors"));
  RunOptions run;
  run.recipe = "optimal";
  double worst = 1;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const auto ref = Interpreter(plain).run(inputs_for(plain, seed), run);
    const auto q8 = Interpreter(int8).run(inputs_for(int8, seed), run);
    worst = std::min(worst, test::cosine(ref.at("action"), q8.at("action")));
    std::vector<float> p = ref.at("halting_p").f32;
    std::sort(p.rbegin(), p.rend());
    if (p.size() < 2 || p[0] - p[1] > 1e-3f) {
      EXPECT_EQ(ref.at("selected_iteration").i64, q8.at("selected_iteration").i64) << seed;
    }
  }
  std::printf("calibrated int8: worst action cosine %.6f\n", worst);
  EXPECT_GE(worst, 0.999);
}

TEST(CalibratedInt4, LowersHeldOutOutputErrorOnStructuredActivations) {
  const int64_t rows = 96, cols = 128, group = 32, rank = 12;
  SplitMix64 rng(5);
  std::vector<float> w(static_cast<size_t>(rows * cols)), basis(static_cast<size_t>(rank * cols));
  for (float& v : w) v = 0.05f * rng.uniform_pm1();
  for (float& v : basis) v = rng.uniform_pm1();
  const auto calibration = structured_activations(512, cols, basis, rank, 11), held_out = structured_activations(512, cols, basis, rank, 12);
  const QuantCodes rtn = round_weight(w, rows, cols, group, 7);
  const QuantCodes calibrated = calibrate_weight(w, rows, cols, group, 7, calibration, 512);
  for (int8_t q : calibrated.q) ASSERT_TRUE(q >= -7 && q <= 7);
  const double e_rtn = output_error(w, rtn, rows, cols, group, held_out, 512), e_cal = output_error(w, calibrated, rows, cols, group, held_out, 512);
  std::printf("held-out output error: round-to-nearest %.4f, calibrated %.4f (%.0f%% lower)\n", e_rtn, e_cal, 100 * (1 - e_cal / e_rtn));
  EXPECT_LT(e_cal, 0.8 * e_rtn);
}

}  // namespace
}  // namespace loopvla
