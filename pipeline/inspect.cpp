#include "pipeline/inspect.h"

#include <filesystem>
#include <map>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "importer/checkpoint.h"
#include "importer/json_file.h"
#include "importer/model_file.h"
#include "importer/model_loader.h"
#include "importer/vision_graph.h"
#include "passes/flops.h"
#include "passes/parameters.h"
#include "runtime/error.h"

namespace loopvla {
namespace {

using ojson = nlohmann::ordered_json;

ojson dtype_summary(const TensorStore& store) {
  std::map<std::string, std::pair<int64_t, uint64_t>> by_dtype;  // tensors, bytes
  for (const auto& [name, ref] : store.tensors()) {
    auto& entry = by_dtype[std::string(dtype_name(ref.info->dtype))];
    entry.first += 1;
    entry.second += ref.info->byte_size();
  }
  ojson out = ojson::object();
  for (const auto& [dtype, counts] : by_dtype) out[dtype] = {{"tensors", counts.first}, {"bytes", counts.second}};
  return out;
}

ojson config_summary(const ModelConfig& model) {
  const DecoderConfig& c = model.decoder;
  ojson rope = {{"theta", c.rope.theta}, {"type", c.rope.type}};
  if (c.rope.type != "default") rope["factor"] = c.rope.factor;
  if (!c.rope.mrope_section.empty()) {
    rope["mrope_section"] = c.rope.mrope_section;
    rope["mrope_interleaved"] = c.rope.mrope_interleaved;
  }
  ojson out = {{"hidden_size", c.hidden_size},     {"layers", c.num_layers},
               {"heads", c.num_heads},             {"kv_heads", c.num_kv_heads},
               {"head_dim", c.head_dim},           {"intermediate_size", c.intermediate_size},
               {"vocab_size", c.vocab_size},       {"max_positions", c.max_positions},
               {"rms_norm_eps", c.rms_norm_eps},   {"rope", rope},
               {"activation", activation_name(c.activation)},
               {"qkv_bias", c.qkv_bias},           {"o_bias", c.o_bias},
               {"mlp_bias", c.mlp_bias},           {"qk_norm", c.qk_norm}};
  if (model.vision) {
    const VisionConfig& v = *model.vision;
    out["vision"] = {{"depth", v.depth}, {"hidden_size", v.hidden_size}, {"heads", v.num_heads},
                     {"intermediate_size", v.intermediate_size}, {"out_hidden_size", v.out_hidden_size},
                     {"patch_size", v.patch_size}, {"temporal_patch_size", v.temporal_patch_size},
                     {"spatial_merge_size", v.spatial_merge_size}, {"position_embeddings", v.num_position_embeddings},
                     {"deepstack_visual_indexes", v.deepstack_visual_indexes}, {"activation", activation_name(v.activation)}};
  }
  return out;
}

// The tower's cost for one image of the given size, counted on the tower graph built for it.
ojson vision_tower_summary(const DecoderCheckpoint& ckpt, const InspectOptions& options) {
  const VisionConfig& v = *ckpt.config.vision;
  const int64_t factor = v.patch_size * v.spatial_merge_size;
  if (options.image_width % factor != 0 || options.image_height % factor != 0) {
    throw InputError("--image-size " + std::to_string(options.image_width) + "x" + std::to_string(options.image_height) +
                     ": both sides must be multiples of patch_size x spatial_merge_size = " + std::to_string(factor));
  }
  const ImageGrid grid{1, options.image_height / v.patch_size, options.image_width / v.patch_size};
  Graph g;
  add_vision_weights(g, ckpt);
  GraphBuilder b(g);
  const ValueId pixels = b.input("pixel_values", {DType::kF32, {grid.h * grid.w, v.patch_values()}});
  const VisionTower tower = build_vision_tower(b, v, std::span<const ImageGrid>(&grid, 1), pixels);
  return {{"image_size", std::to_string(options.image_width) + "x" + std::to_string(options.image_height)},
          {"patches", grid.h * grid.w},
          {"tokens", g.node(tower.image_embeds).type.dims[0]},
          {"deepstack_levels", tower.deepstack.size()},
          {"flops_per_image", count_flops(g, 1).vision}};
}

ojson inspect_checkpoint(const std::string& dir, const InspectOptions& options) {
  const DecoderCheckpoint ckpt = open_hf_checkpoint(dir);
  if (options.check_values) check_tensor_values(ckpt.store);
  const DecoderConfig& c = ckpt.config.decoder;

  std::vector<int64_t> by_group(static_cast<size_t>(TensorGroup::kCount), 0);
  for (const TensorSpec& spec : ckpt.table) {
    if (ckpt.weights.count(spec.name) == 0) continue;
    int64_t n = 1;
    for (int64_t d : spec.shape) n *= d;
    by_group[static_cast<size_t>(spec.group)] += n;
  }
  for (const auto& name : ckpt.vision_tensors) {
    by_group[static_cast<size_t>(TensorGroup::kVision)] += ckpt.store.find(name)->info->element_count();
  }
  ojson params = ojson::object();
  int64_t total = 0;
  for (size_t g = 0; g < by_group.size(); ++g) {
    params[kTensorGroupNames[g]] = by_group[g];
    total += by_group[g];
  }
  params["decoder"] = total - by_group[static_cast<size_t>(TensorGroup::kVision)];
  params["total"] = total;

  std::string tying = "untied";
  if (c.tie_word_embeddings) tying = ckpt.lm_head_stored ? "tied (lm_head stored, identical to the embedding)" : "tied (lm_head absent)";
  return {{"path", dir},
          {"kind", "hf_checkpoint"},
          {"architecture", architecture_name(c.architecture)},
          {"model_type", c.model_type},
          {"config", config_summary(ckpt.config)},
          {"parameters", params},
          {"dtypes", dtype_summary(ckpt.store)},
          {"files", ckpt.store.files().size()},
          {"bytes_on_disk", ckpt.store.bytes_on_disk()},
          {"tensors", ckpt.store.tensors().size()},
          {"tying", tying},
          {"values_checked", options.check_values},
          {"vision_tower", ckpt.config.vision && !ckpt.vision_tensors.empty() ? vision_tower_summary(ckpt, options) : ojson(nullptr)},
          {"notes", ckpt.notes}};
}

// Loop structure, parameter reduction and per-control-step FLOPs of a loop-form file. Source
// FLOPs: every decoder layer costs what one loop layer costs (same shapes); lm_head not counted.
ojson loop_summary(const std::string& path, const Graph& graph, const nlohmann::json& config, int64_t params,
                   const InspectOptions& options) try {
  const auto& loop = config.at("loop");
  const int64_t p = loop.at("anchor_layers"), l = loop.at("loop_layers"), n = loop.at("iterations");
  const int64_t source_layers = config.at("source").at("layers");
  const int64_t source_params = config.at("source").at("parameters");
  const FlopCount f = count_flops(graph, options.seq_len);
  const double per_layer = f.loop_layers / static_cast<double>(l);
  ojson out = {{"anchor_layers", p}, {"loop_layers", l}, {"iterations", n},
               {"source_layers", source_layers}, {"retained_layers", p + l},
               {"heads", loop.at("heads")}, {"heads_trained", config.value("heads_trained", false)},
               {"source_parameters", source_params}, {"parameters", params},
               {"parameter_reduction", 1.0 - static_cast<double>(params) / static_cast<double>(source_params)}};
  if (loop.at("heads").get<bool>()) {
    out["sufficiency_head"] = loop.at("sufficiency_head");
    out["recipe"] = loop.at("recipe");
    out["mask"] = loop.at("mask");
    // The profile and its knobs (files written before profiles existed are the paper's).
    out["profile"] = loop.value("profile", "paper");
    out["heads_use_final_norm"] = loop.value("heads_use_final_norm", true);
    out["action_tap_layer"] = loop.value("action_tap_layer", int64_t{-1});
    out["sufficiency_sigmoids"] = loop.value("sufficiency_sigmoids", int64_t{1});
    out["selection"] = loop.value("selection", "argmax");
    out["absorb_remaining"] = loop.value("absorb_remaining", false);
  }
  if (config.contains("optimize")) out["optimize"] = config["optimize"];
  out["flops"] = {{"seq_len", options.seq_len},
                  {"source", f.other + f.vision + static_cast<double>(source_layers) * per_layer},
                  {"loop_1_iteration", f.at_iterations(1)},
                  {"loop_" + std::to_string(n) + "_iterations", f.at_iterations(n)},
                  {"heads_per_iteration", f.heads}};
  if (f.vision > 0) out["flops"]["vision_tower"] = f.vision;
  return out;
} catch (const nlohmann::json::exception& e) {  // a field missing or of the wrong type
  throw InputError(path + ": loopvla.config: " + e.what());
}

ojson inspect_file(const std::string& path, const InspectOptions& options) {
  const TensorStore store = TensorStore::open_file(path);
  if (options.check_values) check_tensor_values(store);
  int64_t params = 0;
  for (const auto& [name, ref] : store.tensors()) params += ref.info->element_count();
  ojson metadata = ojson::object();
  for (const auto& [key, value] : store.files().front()->metadata()) {
    metadata[key] = value.size() <= 200 ? value : value.substr(0, 200) + "... (" + std::to_string(value.size()) + " bytes)";
  }
  const auto& file_metadata = store.files().front()->metadata();
  if (const auto it = file_metadata.find("loopvla.config"); it != file_metadata.end()) {
    const auto config = parse_json_text(it->second, path + ": loopvla.config");
    // Learned parameters, counted on the graph: unchanged by optimize (fusion, folding, quantization).
    const Graph graph = load_graph(path);
    const ParameterCount counted = count_parameters(graph);
    ojson report = {{"path", path}, {"kind", "loopvla_model"}, {"loop", loop_summary(path, graph, config, counted.learned, options)}};
    const ojson parameters = {{"learned", counted.learned}, {"constants", counted.constants}, {"quantization_scales", counted.quantization_scales}};
    report.update({{"tensors", store.tensors().size()}, {"parameters", parameters}, {"dtypes", dtype_summary(store)},
                   {"bytes_on_disk", store.bytes_on_disk()}, {"values_checked", options.check_values}, {"notes", ojson::array()}});
    // What travels in the file so that nothing of the source is needed to run it.
    ojson assets = ojson::object();
    for (const auto& [key, value] : file_metadata) {
      if (key.rfind(kAssetPrefix, 0) == 0) assets[key.substr(std::string(kAssetPrefix).size())] = {{"bytes", value.size()}};
    }
    report["assets"] = assets;
    if (config.contains("starvla")) report["starvla"] = config["starvla"];
    return report;
  }
  return {{"path", path},
          {"kind", "safetensors"},
          {"tensors", store.tensors().size()},
          {"parameters", {{"total", params}}},
          {"dtypes", dtype_summary(store)},
          {"bytes_on_disk", store.bytes_on_disk()},
          {"metadata", metadata},
          {"values_checked", options.check_values},
          {"notes", ojson::array()}};
}

// A StarVLA policy's prompt, statistics and un-normalization (loopvla.config "starvla").
std::string render_starvla(const ojson& s) {
  std::ostringstream out;
  const ojson& p = s["prompt"];
  const ojson& f = s["frame"];
  const ojson& a = s["action_statistics"];
  out << "  starvla        run " << s["run"].get<std::string>() << ", checkpoint " << s["checkpoint"].get<std::string>() << ", stop_threshold "
      << s["stop_threshold"] << "\n"
      << "  prompt         " << p["cot_prompt"].dump() << " with {instruction} = instruction + " << p["instruction_suffix"].dump()
      << "; images first; then ids " << p["appended_ids"].dump() << "\n"
      << "  frames         " << f["views"] << " views of " << f["width"] << "x" << f["height"] << " RGB\n"
      << "  actions        " << s["unnormalize"].get<std::string>() << " with '" << a["embodiment"].get<std::string>() << "' min " << a["min"].dump()
      << " max " << a["max"].dump() << " mask " << a["mask"].dump() << "\n";
  return out.str();
}

std::string human_count(int64_t n) {
  std::ostringstream s;
  s.precision(3);
  if (n >= 1'000'000'000) s << static_cast<double>(n) / 1e9 << "B";
  else if (n >= 1'000'000) s << static_cast<double>(n) / 1e6 << "M";
  else if (n >= 10'000) s << static_cast<double>(n) / 1e3 << "K";
  else s << n;
  return s.str();
}

}  // namespace

ojson inspect_path(const std::string& path, const InspectOptions& options) {
  if (std::filesystem::is_directory(path)) return inspect_checkpoint(path, options);
  if (!std::filesystem::exists(path)) throw InputError(path + ": no such file or directory");
  return inspect_file(path, options);
}

std::string render_inspect_text(const ojson& r) {
  std::ostringstream out;
  out << r["path"].get<std::string>() << "\n";
  if (r["kind"] == "hf_checkpoint") {
    const ojson& c = r["config"];
    out << "  architecture   " << r["architecture"].get<std::string>() << " (" << r["model_type"].get<std::string>() << ")\n"
        << "  layers         " << c["layers"] << "  hidden " << c["hidden_size"] << "  heads " << c["heads"] << " / kv "
        << c["kv_heads"] << "  head_dim " << c["head_dim"] << "  ffn " << c["intermediate_size"] << "  vocab "
        << c["vocab_size"] << "\n"
        << "  rope           " << c["rope"].dump() << "\n"
        << "  features       activation " << c["activation"].get<std::string>() << ", qk_norm " << c["qk_norm"]
        << ", qkv_bias " << c["qkv_bias"] << ", o_bias " << c["o_bias"] << ", mlp_bias " << c["mlp_bias"] << "\n"
        << "  embeddings     " << r["tying"].get<std::string>() << "\n";
    if (c.contains("vision")) out << "  vision         " << c["vision"].dump() << "\n";
    if (!r["vision_tower"].is_null()) {
      const ojson& t = r["vision_tower"];
      char line[256];
      std::snprintf(line, sizeof line, "  vision tower   %s parameters; one %s image: %lld patches -> %lld tokens, %zu DeepStack levels, %.1f GFLOP\n",
                    human_count(r["parameters"]["vision"]).c_str(), t["image_size"].get<std::string>().c_str(), t["patches"].get<long long>(),
                    t["tokens"].get<long long>(), t["deepstack_levels"].get<size_t>(), t["flops_per_image"].get<double>() / 1e9);
      out << line;
    }
  }
  if (r["kind"] == "loopvla_model") {
    const ojson& l = r["loop"];
    out << "  loop           " << l["anchor_layers"] << " anchor layers + " << l["loop_layers"] << " shared layers x "
        << l["iterations"] << " iterations (" << l["loop_layers"] << "\u2297" << l["iterations"] << ")\n"
        << "  layers         " << l["source_layers"] << " decoder layers -> " << l["retained_layers"] << " retained\n";
    if (l["heads"].get<bool>()) {
      out << "  heads          OFT action head, " << l["sufficiency_head"].get<std::string>() << " sufficiency head ("
          << (l["heads_trained"].get<bool>() ? "trained" : "UNTRAINED: seeded initialization") << "), recipe "
          << l["recipe"].get<std::string>() << ", mask " << l["mask"].get<std::string>() << "\n";
      const int64_t tap = l["action_tap_layer"].get<int64_t>();
      out << "  profile        " << l["profile"].get<std::string>() << ": action head reads "
          << (tap < 0 ? std::string("the iteration's output") : "block layer " + std::to_string(tap) + "'s output")
          << (l["heads_use_final_norm"].get<bool>() ? " (final-normed)" : " (pre-norm)") << ", " << l["sufficiency_sigmoids"].get<int64_t>()
          << " sigmoid(s), selection " << l["selection"].get<std::string>() << (l["absorb_remaining"].get<bool>() ? " over p with the last absorbing the remaining mass" : "")
          << "\n";
    } else {
      out << "  heads          none (the loop alone)\n";
    }
    char line[256];
    const double reduction = l["parameter_reduction"].get<double>();
    std::snprintf(line, sizeof line, "  parameters     %s -> %s (%.1f%% %s)\n", human_count(l["source_parameters"]).c_str(),
                  human_count(l["parameters"]).c_str(), 100.0 * std::abs(reduction), reduction >= 0 ? "fewer" : "more: heads outweigh the dropped layers");
    out << line;
    if (l.contains("optimize")) {
      const ojson& o = l["optimize"];
      out << "  optimized      passes " << o["passes"].dump();
      if (o.contains("memory_plan")) {
        out << ", arena " << o["memory_plan"]["arena_bytes"] << " bytes at " << o["memory_plan"]["seq_len"] << " tokens (naive "
            << o["memory_plan"]["naive_bytes"] << ")";
      }
      out << "\n";
    }
    out << "  FLOPs/step     at " << l["flops"]["seq_len"] << " tokens:";
    for (const auto& [key, value] : l["flops"].items()) {
      if (key == "seq_len") continue;
      std::snprintf(line, sizeof line, " %s %.3g G", key.c_str(), value.get<double>() / 1e9);
      out << line << ",";
    }
    out << "\n";
  }
  out << "  tensors        " << r["tensors"] << " in " << (r.contains("files") ? r["files"].get<int64_t>() : 1)
      << " file(s), " << r["bytes_on_disk"] << " bytes on disk\n";
  out << "  parameters    ";
  for (const auto& [group, count] : r["parameters"].items()) out << " " << group << " " << human_count(count.get<int64_t>());
  out << "\n  dtypes        ";
  for (const auto& [dtype, d] : r["dtypes"].items()) out << " " << dtype << " (" << d["tensors"] << " tensors, " << d["bytes"] << " bytes)";
  out << "\n";
  if (r.contains("metadata")) {
    for (const auto& [key, value] : r["metadata"].items()) out << "  metadata       " << key << " = " << value.get<std::string>() << "\n";
  }
  if (r.contains("assets") && !r["assets"].empty()) {
    out << "  assets        ";
    for (const auto& [name, a] : r["assets"].items()) out << " " << name << " (" << a["bytes"] << " bytes)";
    out << "\n";
  }
  if (r.contains("starvla")) out << render_starvla(r["starvla"]);
  out << "  values         " << (r["values_checked"].get<bool>() ? "checked: all finite" : "not checked (--check-values)") << "\n";
  for (const auto& note : r["notes"]) out << "  note: " << note.get<std::string>() << "\n";
  return out.str();
}

}  // namespace loopvla
