#include "importer/starvla_run.h"

#include <algorithm>
#include <filesystem>
#include <regex>

#include <yaml-cpp/yaml.h>

#include "importer/json_file.h"
#include "runtime/error.h"

namespace loopvla {
namespace fs = std::filesystem;
namespace {

// config.yaml's node at a dotted path; an InputError naming the path when it is missing.
YAML::Node yaml_at(const YAML::Node& root, const std::string& path, const std::string& file, bool required = true) {
  YAML::Node node = YAML::Clone(root);
  size_t start = 0;
  while (start <= path.size()) {
    const size_t dot = std::min(path.find('.', start), path.size());
    const std::string key = path.substr(start, dot - start);
    if (!node.IsMap() || !node[key]) {
      if (!required) return YAML::Node();
      throw InputError(file + ": missing key '" + path + "'");
    }
    node = node[key];
    start = dot + 1;
  }
  return node;
}

template <typename T>
T yaml_value(const YAML::Node& root, const std::string& path, const std::string& file) {
  const YAML::Node node = yaml_at(root, path, file);
  try {
    if (!node.IsScalar()) throw YAML::Exception(YAML::Mark::null_mark(), "not a scalar");
    return node.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(file + ": key '" + path + "' is not " + (std::is_same_v<T, std::string> ? "a string" : "a number"));
  }
}

StarvlaRunConfig read_run_config(const std::string& file) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(file);
  } catch (const YAML::Exception& e) {
    throw InputError(file + ": not valid YAML: " + e.what());
  }
  StarvlaRunConfig c;
  c.block_layers = yaml_value<int64_t>(root, "framework.qwenvl.num_preserved_layers", file);
  c.loops = yaml_value<int64_t>(root, "framework.qwenvl.num_loop", file);
  c.stop_threshold = yaml_value<double>(root, "framework.qwenvl.stop_threshold", file);
  c.action_dim = yaml_value<int64_t>(root, "framework.action_model.action_dim", file);
  const int64_t past = yaml_value<int64_t>(root, "framework.action_model.past_action_window_size", file);
  const int64_t future = yaml_value<int64_t>(root, "framework.action_model.future_action_window_size", file);
  c.chunk = past + 1 + future;
  c.cot_prompt = yaml_at(root, "datasets.vla_data.CoT_prompt", file, false) ? yaml_value<std::string>(root, "datasets.vla_data.CoT_prompt", file) : "{instruction}";

  if (c.block_layers < 1 || c.loops < 1 || c.block_layers * c.loops != kStarvlaLayerApplications) {
    throw InputError(file + ": num_preserved_layers " + std::to_string(c.block_layers) + " x num_loop " + std::to_string(c.loops) +
                     " must be " + std::to_string(kStarvlaLayerApplications) + " (LoopOFT replaces the 24 layers after its 4 anchors)");
  }
  if (!(c.stop_threshold >= 0.0 && c.stop_threshold <= 1.0)) throw InputError(file + ": framework.qwenvl.stop_threshold must be within [0, 1]");
  if (c.action_dim < 1 || past < 0 || future < 0) throw InputError(file + ": framework.action_model sizes must be positive");
  if (c.cot_prompt.find("{instruction}") == std::string::npos) throw InputError(file + ": datasets.vla_data.CoT_prompt has no {instruction}");
  return c;
}

std::vector<double> number_list(const nlohmann::json& stats, const char* key, const std::string& where, int64_t dims) {
  if (!stats.contains(key) || !stats[key].is_array()) throw InputError(where + ": missing list '" + key + "'");
  std::vector<double> values;
  for (const auto& v : stats[key]) {
    if (!v.is_number()) throw InputError(where + ": '" + key + "' holds a value that is not a number");
    values.push_back(v.get<double>());
  }
  if (static_cast<int64_t>(values.size()) != dims) {
    throw InputError(where + ": '" + key + "' has " + std::to_string(values.size()) + " values but the action has " + std::to_string(dims));
  }
  return values;
}

ActionStatistics read_action_statistics(const std::string& file, const std::string& embodiment, int64_t dims) {
  const nlohmann::json all = read_json_file(file);
  if (!all.is_object() || !all.contains(embodiment)) {
    std::string keys;
    if (all.is_object()) {
      for (const auto& [k, v] : all.items()) keys += (keys.empty() ? "" : ", ") + k;
    }
    throw InputError(file + ": no statistics for embodiment '" + embodiment + "' (present: " + (keys.empty() ? "none" : keys) + ")");
  }
  const std::string where = file + ": " + embodiment + ".action";
  if (!all[embodiment].is_object() || !all[embodiment].contains("action") || !all[embodiment]["action"].is_object()) {
    throw InputError(where + " is missing");
  }
  const nlohmann::json& action = all[embodiment]["action"];
  ActionStatistics s{embodiment, number_list(action, "min", where, dims), number_list(action, "max", where, dims), {}};
  if (action.contains("mask")) {
    if (!action["mask"].is_array() || static_cast<int64_t>(action["mask"].size()) != dims) throw InputError(where + ": 'mask' must be a list of " + std::to_string(dims) + " booleans");
    for (const auto& m : action["mask"]) {
      if (!m.is_boolean()) throw InputError(where + ": 'mask' holds a value that is not a boolean");
      s.mask.push_back(m.get<bool>());
    }
  } else {
    s.mask.assign(static_cast<size_t>(dims), true);
  }
  return s;
}

// checkpoints/steps_<N>_pytorch_model.pt or steps_<N>_model.safetensors with the highest N.
std::string highest_step_checkpoint(const fs::path& run) {
  const fs::path dir = run / "checkpoints";
  if (!fs::is_directory(dir)) throw InputError(run.string() + ": no checkpoints/ directory (pass --checkpoint FILE)");
  static const std::regex pattern(R"(steps_(\d+)_(pytorch_model\.pt|model\.safetensors))");
  long long best = -1;
  std::string chosen;
  for (const auto& entry : fs::directory_iterator(dir)) {
    std::smatch m;
    const std::string name = entry.path().filename().string();
    if (!entry.is_regular_file() || !std::regex_match(name, m, pattern)) continue;
    const long long step = std::stoll(m[1].str());
    if (step > best) {
      best = step;
      chosen = entry.path().string();
    } else if (step == best) {
      throw InputError(dir.string() + ": step " + std::to_string(step) + " is saved twice (" + fs::path(chosen).filename().string() + ", " + name + "); pass --checkpoint FILE");
    }
  }
  if (chosen.empty()) throw InputError(dir.string() + ": no steps_<N>_pytorch_model.pt or steps_<N>_model.safetensors");
  return chosen;
}

}  // namespace

bool is_starvla_run(const std::string& dir) { return fs::is_directory(dir) && fs::exists(fs::path(dir) / "config.yaml"); }

StarvlaRun read_starvla_run(const std::string& dir, const std::string& checkpoint, const std::string& embodiment) {
  const fs::path run(dir);
  if (!is_starvla_run(dir)) throw InputError(dir + ": not a StarVLA run (no config.yaml)");
  StarvlaRun r;
  r.directory = dir;
  r.config = read_run_config((run / "config.yaml").string());
  r.action_statistics = read_action_statistics((run / "dataset_statistics.json").string(), embodiment, r.config.action_dim);
  if (checkpoint.empty()) {
    r.checkpoint = highest_step_checkpoint(run);
  } else {
    const fs::path given(checkpoint);
    r.checkpoint = (given.is_absolute() || fs::exists(given) ? given : run / given).string();
    if (!fs::is_regular_file(r.checkpoint)) throw InputError("--checkpoint " + checkpoint + ": no such file");
  }
  return r;
}

}  // namespace loopvla
