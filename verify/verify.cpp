#include "verify/verify.h"

#include <filesystem>
#include <set>
#include <sstream>

#include "graph/ir.h"
#include "importer/model_loader.h"
#include "runtime/io/tensor_io.h"
#include "runtime/error.h"
#include "interpreter/interpreter.h"
#include "runtime/random.h"
#include "verify/plot.h"
#include "verify/stage.h"

namespace loopvla {
namespace {

// What a model needs from its inputs: the placeholder runs its placement ops look for.
struct InputNeeds {
  int64_t vocab = 0;
  std::vector<std::pair<int64_t, int64_t>> placeholders;  // (token id, count) appended after the prompt
  int64_t image_token = -1, visual_tokens = 0, hidden = 0;
  std::set<int64_t> avoided;  // ids random text must not use (image placeholders of M-RoPE models)
};

void collect_needs(const Graph& g, InputNeeds& needs) {
  if (const auto it = g.attrs().find("image_token_id"); it != g.attrs().end()) needs.avoided.insert(std::get<int64_t>(it->second));
  for (ValueId id : g.top()) {
    const Node& n = g.node(id);
    if (n.kind == OpKind::kEmbed) {
      const int64_t v = g.node(n.operands[0]).type.dims[0];
      needs.vocab = needs.vocab == 0 ? v : std::min(needs.vocab, v);
      needs.hidden = n.type.dims[1];
    }
    if (n.kind == OpKind::kInput && attr_string(n, "name") == "visual_embeds") needs.visual_tokens = n.type.dims[0];
    if (n.kind != OpKind::kTokenPositions) continue;
    const int64_t token = attr_ints(n, "token_ids").front(), count = attr_int(n, "count");
    if (n.name == "place.visual_positions") {
      needs.image_token = token;
      continue;
    }
    bool known = false;
    for (const auto& [t, c] : needs.placeholders) known |= t == token;
    if (!known) needs.placeholders.emplace_back(token, count);
  }
}

std::map<std::string, HostTensor> random_inputs(const InputNeeds& needs, const VerifyOptions& o) {
  if (needs.vocab == 0) throw InputError("verify: cannot make random inputs: a model has no embedding");
  std::set<int64_t> special = needs.avoided;
  for (const auto& [t, c] : needs.placeholders) special.insert(t);
  if (needs.image_token >= 0) special.insert(needs.image_token);
  SplitMix64 rng(o.seed);
  auto text_token = [&] {
    int64_t t;
    do t = static_cast<int64_t>(rng.next() % static_cast<uint64_t>(needs.vocab));
    while (special.count(t));
    return t;
  };
  std::vector<int64_t> ids;
  std::map<std::string, HostTensor> inputs;
  for (int64_t i = 0; i < o.seq_len; ++i) {
    ids.push_back(text_token());
    if (i == 1 && needs.visual_tokens > 0) {  // one image of 1 x 2 x (2V) patches: V merged tokens
      for (int64_t v = 0; v < needs.visual_tokens; ++v) ids.push_back(needs.image_token);
      inputs["image_grid_thw"] = HostTensor::ints({1, 3}, {1, 2, 2 * needs.visual_tokens});
      std::vector<float> visual(static_cast<size_t>(needs.visual_tokens * needs.hidden));
      for (float& x : visual) x = rng.uniform_pm1();
      inputs["visual_embeds"] = HostTensor::floats({needs.visual_tokens, needs.hidden}, std::move(visual));
    }
  }
  for (const auto& [token, count] : needs.placeholders) ids.insert(ids.end(), static_cast<size_t>(count), token);
  inputs["input_ids"] = HostTensor::ints({static_cast<int64_t>(ids.size())}, ids);
  return inputs;
}

// Splits stacked per-iteration outputs into one tensor per iteration.
HostTensor row(const HostTensor& stack, int64_t r) {
  HostTensor t;
  t.dtype = stack.dtype;
  t.shape.assign(stack.shape.begin() + 1, stack.shape.end());
  const size_t width = static_cast<size_t>(t.element_count());
  t.f32.assign(stack.f32.begin() + static_cast<long>(r * width), stack.f32.begin() + static_cast<long>((r + 1) * width));
  return t;
}

HostTensor scalar(float v) { return HostTensor::floats({}, {v}); }

bool is_loop_output(const std::string& name) {
  static const std::set<std::string> loop = {"actions", "halting_s", "halting_p", "remaining"};
  return loop.count(name) != 0;
}

class Verification {
 public:
  Verification(const VerifyOptions& o) : o_(o) {}

  VerifyResult run(const std::string& path_a, const std::string& path_b) {
    // Given inputs are read first: an HF directory's tower is built for their images.
    std::map<std::string, HostTensor> given;
    std::vector<ImageGrid> grids;
    if (!o_.inputs_path.empty()) {
      given = read_tensor_file(o_.inputs_path);
      if (given.count("pixel_values")) grids = image_grids_of(given);
    }
    const Stage a(path_a, grids), b(path_b, grids);
    const auto inputs = o_.inputs_path.empty() ? prepare_inputs(a, b) : given;
    if (!o_.inputs_path.empty()) report_["inputs"] = o_.inputs_path;
    RunOptions options;
    options.mark_all = o_.mark_all;
    options.recipe = o_.recipe;
    options.threads = o_.threads;
    if (o_.mark_all && (a.is_runtime() || b.is_runtime())) text_ << "note: a generated runtime has no per-layer marks; --mark all compares outputs only\n";
    const PreprocessorConfig* frames = o_.preprocessor ? &*o_.preprocessor : nullptr;
    const auto ra = a.run(inputs, options, frames);
    const auto rb = b.run(inputs, options, frames);
    report_["a"] = path_a;
    report_["b"] = path_b;
    report_["tolerance"] = {{"atol", o_.tolerance.atol}, {"rtol", o_.tolerance.rtol}, {"check_stat", o_.tolerance.check_stat}};
    compare_outputs(ra, rb);
    if (o_.mark_all) compare_marks(ra, rb);
    return finish();
  }

 private:
  std::map<std::string, HostTensor> prepare_inputs(const Stage& a, const Stage& b) {
    if (!o_.inputs_path.empty()) {
      report_["inputs"] = o_.inputs_path;
      return read_tensor_file(o_.inputs_path);
    }
    if (a.graph() == nullptr && b.graph() == nullptr) {
      throw InputError("verify: random inputs need a model on one side (two generated runtimes carry no IR); give --inputs");
    }
    InputNeeds needs;
    if (a.graph() != nullptr) collect_needs(*a.graph(), needs);
    if (b.graph() != nullptr) collect_needs(*b.graph(), needs);
    auto inputs = random_inputs(needs, o_);
    const std::string path = o_.save_inputs.empty()
                                 ? (std::filesystem::temp_directory_path() / ("loopvla-verify-inputs-seed" + std::to_string(o_.seed) + ".safetensors")).string()
                                 : o_.save_inputs;
    write_tensor_file(path, inputs, {{"loopvla.verify_seed", std::to_string(o_.seed)}});
    report_["inputs"] = path;
    text_ << "inputs: seeded random (seed " << o_.seed << "), saved to " << path << " (replay with --inputs)\n";
    return inputs;
  }

  void add(const Comparison& c, const char* section) {
    report_[section].push_back(c.to_json());
    all_passed_ &= c.passed;
    if (!c.passed && first_failure_.empty()) first_failure_ = c.name;
  }

  void describe(const Comparison& c) {
    char line[400];
    if (!c.shapes_match) {
      text_ << (c.passed ? "  ok   " : "  FAIL ") << c.name << ": shapes differ " << shape_string(c.shape_a) << " vs " << shape_string(c.shape_b) << "\n";
      return;
    }
    std::snprintf(line, sizeof line, "  %s %-28s max abs %.3e (at %lld)  max rel %.3e  mean abs %.3e  rms %.3e  cosine %.9f  min atol %.3e  min rtol %.3e\n",
                  c.passed ? "ok  " : "FAIL", c.name.c_str(), c.max_abs, static_cast<long long>(c.max_abs_index), c.max_rel, c.mean_abs, c.rms,
                  c.cosine, c.min_atol, c.min_rtol);
    text_ << line;
  }

  void compare_outputs(const Interpreter::Traced& ra, const Interpreter::Traced& rb) {
    report_["outputs"] = nlohmann::ordered_json::array();
    text_ << "outputs:\n";
    const auto& oa = ra.outputs;
    const auto& ob = rb.outputs;
    std::set<std::string> marks(ra.mark_order.begin(), ra.mark_order.end());
    marks.insert(rb.mark_order.begin(), rb.mark_order.end());
    bool any = false;
    for (const auto& [name, ta] : oa) {
      if (marks.count(name) || !ob.count(name) || is_loop_output(name)) continue;
      const Comparison c = compare_tensors(name, ta, ob.at(name), o_.tolerance);
      describe(c);
      if (!c.passed || name == "hidden_states" || name == "action") text_ << render_histogram(c);
      add(c, "outputs");
      any = true;
    }
    if (oa.count("actions") && ob.count("actions")) compare_iterations(oa, ob);
    if (!any && !oa.count("actions")) throw InputError("verify: the two models share no output to compare");
  }

  // Loop models: candidate actions, s and p per iteration, remaining mass, and the decisions.
  void compare_iterations(const std::map<std::string, HostTensor>& oa, const std::map<std::string, HostTensor>& ob) {
    const int64_t na = oa.at("actions").shape[0], nb = ob.at("actions").shape[0];
    text_ << "per iteration (iterations run: " << na << " vs " << nb << "):\n";
    report_["iterations"] = nlohmann::ordered_json::array();
    for (int64_t n = 0; n < std::min(na, nb); ++n) {
      const std::string it = "[iteration " + std::to_string(n + 1) + "]";
      for (const auto& c : {compare_tensors("actions" + it, row(oa.at("actions"), n), row(ob.at("actions"), n), o_.tolerance),
                            compare_tensors("halting_s" + it, scalar(oa.at("halting_s").f32[static_cast<size_t>(n)]), scalar(ob.at("halting_s").f32[static_cast<size_t>(n)]), o_.tolerance),
                            compare_tensors("halting_p" + it, scalar(oa.at("halting_p").f32[static_cast<size_t>(n)]), scalar(ob.at("halting_p").f32[static_cast<size_t>(n)]), o_.tolerance),
                            compare_tensors("remaining" + it, scalar(oa.at("remaining").f32[static_cast<size_t>(n + 1)]), scalar(ob.at("remaining").f32[static_cast<size_t>(n + 1)]), o_.tolerance)}) {
        describe(c);
        add(c, "iterations");
        if (c.name.rfind("actions", 0) == 0) action_error_.push_back(c.max_abs);
        if (c.name.rfind("halting_s", 0) == 0) s_error_.push_back(c.max_abs);
        if (c.name.rfind("halting_p", 0) == 0) p_error_.push_back(c.max_abs);
      }
    }
    const bool same_run = na == nb;
    const bool same_selection = oa.at("selected_iteration").i64 == ob.at("selected_iteration").i64;
    text_ << "  " << (same_run ? "ok  " : "FAIL") << " iterations run agree (" << na << " vs " << nb << ")\n";
    text_ << "  " << (same_selection ? "ok  " : "FAIL") << " selected iteration agrees (" << oa.at("selected_iteration").i64[0] << " vs "
          << ob.at("selected_iteration").i64[0] << ")\n";
    report_["decisions"] = {{"iterations_run", {na, nb}}, {"selected_iteration", {oa.at("selected_iteration").i64[0], ob.at("selected_iteration").i64[0]}},
                            {"iterations_run_agree", same_run}, {"selected_iteration_agree", same_selection}};
    all_passed_ &= same_run && same_selection;
    if ((!same_run || !same_selection) && first_failure_.empty()) first_failure_ = same_run ? "selected_iteration" : "iterations_run";
  }

  // Every marked value both models have, in A's execution order. A loop model's first iteration
  // stands for the plain layer of the same name ("layers.5.iter1" ~ "layers.5").
  void compare_marks(const Interpreter::Traced& ra, const Interpreter::Traced& rb) {
    report_["layers"] = nlohmann::ordered_json::array();
    text_ << "layers (execution order):\n";
    auto find_b = [&](const std::string& name) -> const HostTensor* {
      if (const auto it = rb.outputs.find(name); it != rb.outputs.end()) return &it->second;
      const std::string suffix = ".iter1";
      if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0) {
        if (const auto it = rb.outputs.find(name.substr(0, name.size() - suffix.size())); it != rb.outputs.end()) return &it->second;
      }
      if (const auto it = rb.outputs.find(name + suffix); it != rb.outputs.end()) return &it->second;
      return nullptr;
    };
    for (const std::string& name : ra.mark_order) {
      const HostTensor* tb = find_b(name);
      if (tb == nullptr) continue;
      const Comparison c = compare_tensors(name, ra.outputs.at(name), *tb, o_.tolerance);
      describe(c);
      report_["layers"].push_back(c.to_json());
      layer_names_.push_back(name);
      layer_max_.push_back(c.max_abs);
      layer_rms_.push_back(c.rms);
      all_passed_ &= c.passed;
      if (!c.passed && first_divergence_.empty()) {
        first_divergence_ = name;
        if (o_.fail_fast) {
          text_ << "  (--fail-fast: stopped at the first divergence)\n";
          break;
        }
      }
    }
  }

  VerifyResult finish() {
    if (!first_divergence_.empty()) {
      text_ << "first divergence: " << first_divergence_ << "\n";
      report_["first_divergence"] = first_divergence_;
    }
    if (!o_.plot_dir.empty()) write_plots();
    report_["passed"] = all_passed_;
    text_ << (all_passed_ ? "PASSED" : "FAILED") << " (atol " << o_.tolerance.atol << ", rtol " << o_.tolerance.rtol << ", check-stat "
          << o_.tolerance.check_stat << ")" << (all_passed_ || first_failure_.empty() ? "" : "; first failing check: " + first_failure_) << "\n";
    return {all_passed_, text_.str(), report_};
  }

  void write_plots() {
    std::filesystem::create_directories(o_.plot_dir);
    if (!layer_names_.empty()) {
      write_line_chart(o_.plot_dir + "/error_per_layer.png", "Error per layer (B vs A)", "layer output, execution order", "absolute error",
                       layer_names_, {{"max |a-b|", layer_max_}, {"rms(a-b)", layer_rms_}}, true);
      text_ << "plot: " << o_.plot_dir << "/error_per_layer.png\n";
    }
    if (!action_error_.empty()) {
      std::vector<std::string> ticks;
      for (size_t i = 0; i < action_error_.size(); ++i) ticks.push_back(std::to_string(i + 1));
      write_line_chart(o_.plot_dir + "/error_per_iteration.png", "Error per loop iteration (B vs A)", "loop iteration", "absolute error", ticks,
                       {{"actions max |a-b|", action_error_}, {"s |a-b|", s_error_}, {"p |a-b|", p_error_}}, true);
      text_ << "plot: " << o_.plot_dir << "/error_per_iteration.png\n";
    }
  }

  const VerifyOptions& o_;
  std::ostringstream text_;
  nlohmann::ordered_json report_ = nlohmann::ordered_json::object();
  bool all_passed_ = true;
  std::string first_failure_, first_divergence_;
  std::vector<std::string> layer_names_;
  std::vector<double> layer_max_, layer_rms_, action_error_, s_error_, p_error_;
};

}  // namespace

VerifyResult verify_models(const std::string& a, const std::string& b, const VerifyOptions& options) {
  if (options.inputs_path.empty() == !options.random_inputs) throw InputError("verify: give exactly one of --inputs and --random-inputs");
  if (options.seq_len < 1) throw InputError("verify: --seq-len must be at least 1");
  return Verification(options).run(a, b);
}

}  // namespace loopvla
