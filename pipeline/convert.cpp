#include "pipeline/convert.h"

#include <algorithm>
#include <memory>

#include "importer/checkpoint.h"
#include "importer/decoder_graph.h"
#include "importer/head_weights.h"
#include "importer/model_file.h"
#include "passes/loopvla_passes.h"
#include "passes/passes.h"
#include "runtime/error.h"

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
  std::shared_ptr<HeadWeights> trained;
  if (spec.heads && !options.heads_path.empty()) trained = load_head_weights(spec, c.hidden_size, options.heads_path);
  context.register_head_weights = [trained, spec, hidden = c.hidden_size, seed = options.seed](Graph& g) {
    if (trained)
      register_head_weights(g, trained);
    else
      register_seeded_head_weights(g, spec, hidden, seed);
  };
  return context;
}

nlohmann::json convert_checkpoint(const std::string& hf_dir, const std::string& out_path, const ConvertOptions& options) {
  auto ckpt = std::make_shared<DecoderCheckpoint>(open_hf_checkpoint(hf_dir));
  const DecoderConfig& c = ckpt->config.decoder;
  PassContext context = conversion_context(*ckpt, options);
  const LoopSpec& spec = *context.spec;
  const bool trained = spec.heads && !options.heads_path.empty();
  Graph graph = build_decoder_graph(ckpt, DecoderGraphOptions{options.seq_bound, false, options.image_grids});
  PassManager(pipeline_passes("convert")).run(graph, options.passes, context);

  int64_t loop_parameters = 0;
  for (const auto& [name, w] : graph.weights()) loop_parameters += element_count(w.shape);
  nlohmann::json config = {
      {"format", 1},
      {"source",
       {{"path", hf_dir},
        {"architecture", architecture_name(c.architecture)},
        {"layers", c.num_layers},
        {"parameters", decoder_parameters(*ckpt)},
        {"hf_config", ckpt->config.raw}}},
      {"loop", spec_json(spec)},
      {"parameters", loop_parameters},
      {"heads_trained", trained},
      {"heads_origin", !spec.heads ? "none"
                       : trained   ? options.heads_path
                                   : seeded_heads_origin(options.seed)},
      {"passes", {"truncate", "loopify", spec.heads ? "attach_heads" : "", "dce"}},
  };
  config["passes"].erase(std::remove(config["passes"].begin(), config["passes"].end(), ""), config["passes"].end());
  write_model_file(out_path, graph, config);
  return config;
}

}  // namespace loopvla
