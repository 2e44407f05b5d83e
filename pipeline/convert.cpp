#include "pipeline/convert.h"

#include <algorithm>
#include <memory>

#include "importer/checkpoint.h"
#include "importer/decoder_graph.h"
#include "importer/head_weights.h"
#include "importer/model_file.h"
#include "importer/starvla_checkpoint.h"
#include "pipeline/preprocess.h"
#include "passes/loopvla_passes.h"
#include "passes/passes.h"
#include "runtime/error.h"
#include "runtime/halting.h"

namespace loopvla {
namespace {

int64_t decoder_parameters(const DecoderCheckpoint& ckpt) {
  int64_t total = 0;
  for (const auto& [name, ref] : ckpt.weights) total += ref.info->element_count();
  return total;
}

nlohmann::json spec_json(const LoopSpec& s) {
  nlohmann::json j = {{"anchor_layers", s.anchor_layers}, {"loop_layers", s.loop_layers}, {"iterations", s.iterations}, {"heads", s.heads}};
  if (!s.heads) return j;
  j.update({{"action_tokens", s.action_tokens},
            {"sufficiency_tokens", s.sufficiency_tokens},
            {"chunk", s.chunk},
            {"action_dim", s.action_dim},
            {"sufficiency_head", s.sufficiency_head},
            {"cross_attn_layers", s.cross_attn_layers},
            {"cross_attn_heads", s.cross_attn_heads},
            {"pe_base", s.pe_base},
            {"mask", s.mask},
            {"action_bidirectional", s.action_bidirectional},
            {"heads_use_final_norm", s.heads_use_final_norm},
            {"recipe", s.recipe},
            {"profile", s.profile},
            {"action_tap_layer", s.action_tap_layer},
            {"sufficiency_sigmoids", s.sufficiency_sigmoids},
            {"selection", s.selection},
            {"absorb_remaining", s.absorb_remaining},
            {"action_token_ids", s.action_token_ids},
            {"sufficiency_token_ids", s.sufficiency_token_ids},
            {"visual_tokens", s.visual_tokens}});
  return j;
}

}  // namespace

// DeepStack adds the tower's features after decoder layers 0..levels-1: those layers must stay
// anchors (a loop body runs the same layers every iteration, with no image features).
static void check_image_conversion(const DecoderCheckpoint& checkpoint, const ConvertOptions& options) {
  if (options.image_grids.empty()) return;
  const auto& vision = checkpoint.config.vision;
  if (!vision) throw InputError(checkpoint.directory + ": --image-grid given for a model without a vision tower");
  const auto levels = static_cast<int64_t>(vision->deepstack_visual_indexes.size());
  if (options.spec.anchor_layers < levels) {
    throw InputError("--anchor-layers " + std::to_string(options.spec.anchor_layers) + " is fewer than the " + std::to_string(levels) +
                     " DeepStack levels of the vision tower: DeepStack layers 0.." + std::to_string(levels - 1) + " must be anchors");
  }
  if (options.spec.visual_tokens > 0) throw InputError("--visual-tokens and --image-grid contradict each other (the tower computes the visual embeddings)");
}

PassContext conversion_context(const DecoderCheckpoint& checkpoint, const ConvertOptions& options) {
  const DecoderConfig& c = checkpoint.config.decoder;
  validate_loop_spec(options.spec, c.num_layers, c.hidden_size, c.num_heads, c.vocab_size);
  check_image_conversion(checkpoint, options);
  PassContext context;
  context.spec = resolve_loop_spec(options.spec, c.num_heads, c.vocab_size);
  const LoopSpec spec = *context.spec;
  std::shared_ptr<const HeadWeights> trained = options.trained_heads;
  if (spec.heads && !trained && !options.heads_path.empty()) trained = load_head_weights(spec, c.hidden_size, options.heads_path);
  context.register_head_weights = [trained, spec, hidden = c.hidden_size, seed = options.seed](Graph& g) {
    if (trained)
      register_head_weights(g, trained);
    else
      register_seeded_head_weights(g, spec, hidden, seed);
  };
  return context;
}

namespace {

// The conversion of an opened checkpoint; `source` describes it in the metadata, `extra` adds
// top-level entries to loopvla.config, `assets` travel in the file.
nlohmann::json convert_opened(std::shared_ptr<DecoderCheckpoint> ckpt, const std::string& source, const std::string& out_path, const ConvertOptions& options,
                              const nlohmann::json& extra, const ModelAssets& assets) {
  const DecoderConfig& c = ckpt->config.decoder;
  PassContext context = conversion_context(*ckpt, options);
  const LoopSpec& spec = *context.spec;
  const bool trained = spec.heads && (options.trained_heads || !options.heads_path.empty());
  const std::string heads_origin = !spec.heads ? "none" : options.trained_heads ? options.trained_heads->origin : trained ? options.heads_path : seeded_heads_origin(options.seed);
  Graph graph = build_decoder_graph(ckpt, DecoderGraphOptions{options.seq_bound, false, options.image_grids});
  PassManager(pipeline_passes("convert")).run(graph, options.passes, context);

  int64_t loop_parameters = 0;
  for (const auto& [name, w] : graph.weights()) loop_parameters += element_count(w.shape);
  nlohmann::json config = {
      {"format", 1},
      {"source",
       {{"path", source},
        {"architecture", architecture_name(c.architecture)},
        {"layers", c.num_layers},
        {"parameters", decoder_parameters(*ckpt)},
        {"hf_config", ckpt->config.raw}}},
      {"loop", spec_json(spec)},
      {"parameters", loop_parameters},
      {"heads_trained", trained},
      {"heads_origin", heads_origin},
      {"passes", {"truncate", "loopify", spec.heads ? "attach_heads" : "", "dce"}},
  };
  config["passes"].erase(std::remove(config["passes"].begin(), config["passes"].end(), ""), config["passes"].end());
  config.update(extra);
  write_model_file(out_path, graph, config, assets);
  return config;
}

// What the StarVLA policy's prompt, statistics and un-normalization are (loopvla.config "starvla").
nlohmann::json starvla_metadata(const StarvlaRun& run, const StarvlaSource& source, const LoopSpec& spec) {
  std::string placeholders;
  for (int64_t k = 0; k < spec.action_tokens; ++k) placeholders += "\xF0\x9F\x94\x8D";  // 🔍, token 146663
  const ActionStatistics& a = run.action_statistics;
  return {{"run", run.directory},
          {"checkpoint", run.checkpoint},
          {"base_model", source.base_dir},
          {"stop_threshold", run.config.stop_threshold},
          {"prompt",
           {{"cot_prompt", run.config.cot_prompt},
            // LoopOFT.predict_action appends this to the instruction before the CoT wrapper.
            {"instruction_suffix", " Please predict the next " + std::to_string(run.config.chunk) + " robot actions: <action>" + placeholders + "<action>."},
            {"images_first", true},
            {"appended_ids", spec.sufficiency_token_ids}}},
          {"frame", {{"width", source.frame_width}, {"height", source.frame_height}, {"views", source.views}}},
          {"action_statistics", {{"embodiment", a.embodiment}, {"min", a.min}, {"max", a.max}, {"mask", a.mask}}},
          {"unnormalize", "libero_min_max"}};
}

// The grids the base model's preprocessing gives `views` frames of the client's size.
std::vector<ImageGrid> starvla_image_grids(const StarvlaSource& source, const ModelAssets& assets) {
  const auto config_text = assets.find("preprocessor_config.json");
  if (config_text == assets.end()) throw InputError(source.base_dir + ": no preprocessor_config.json (the run's camera preprocessing)");
  const PreprocessorConfig pre = parse_preprocessor_config(config_text->second, source.base_dir + "/preprocessor_config.json");
  const ImageSize size = preprocessed_size(pre, source.frame_height, source.frame_width);
  const ImageGrid grid{1, size.height / pre.patch_size, size.width / pre.patch_size};
  return std::vector<ImageGrid>(static_cast<size_t>(source.views), grid);
}

}  // namespace

nlohmann::json convert_checkpoint(const std::string& hf_dir, const std::string& out_path, const ConvertOptions& options) {
  auto ckpt = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(hf_dir));
  return convert_opened(ckpt, hf_dir, out_path, options, nlohmann::json::object(), hf_directory_assets(hf_dir));
}

nlohmann::json convert_starvla_run(const StarvlaSource& source, const std::string& out_path, ConvertOptions options) {
  const StarvlaRun run = read_starvla_run(source.run_dir, source.checkpoint, source.embodiment);
  LoopSpec& spec = options.spec;
  if (spec.profile != "starvla") throw InputError(source.run_dir + ": a StarVLA run converts under --profile starvla (its code's semantics), not " + spec.profile);
  if (!spec.heads) throw InputError(source.run_dir + ": --no-heads does not apply to a trained StarVLA run");
  spec.anchor_layers = kStarvlaAnchorLayers;
  spec.loop_layers = run.config.block_layers;
  spec.iterations = run.config.loops;
  spec.action_tokens = spec.chunk = run.config.chunk;
  spec.action_dim = run.config.action_dim;
  if (!source.recipe_given) spec.recipe = HaltingRecipe{HaltingRecipe::Kind::kRemaining, 0, run.config.stop_threshold}.to_string();
  if (source.views < 1 || source.frame_width < 1 || source.frame_height < 1) throw InputError("the frame size and view count must be positive");
  const ModelAssets assets = hf_directory_assets(source.base_dir);
  if (!assets.count("tokenizer.json")) throw InputError(source.base_dir + ": no tokenizer.json (the policy's prompt is tokenized with it)");
  if (options.image_grids.empty()) options.image_grids = starvla_image_grids(source, assets);

  const StarvlaCheckpoint ckpt = open_starvla_checkpoint(run, source.base_dir, spec);
  options.trained_heads = ckpt.heads;
  return convert_opened(ckpt.decoder, run.checkpoint, out_path, options, {{"starvla", starvla_metadata(run, source, spec)}}, assets);
}

}  // namespace loopvla
