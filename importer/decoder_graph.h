// The full decoder of a checkpoint as a graph of fine-grained ops:
//   h = embed(input_ids)
//   per layer: h += o_proj(attention(rope(qk_norm(q)), rope(qk_norm(k)), v)) of rms_norm(h)
//              h += down(act(gate(x)) * up(x)) of x = rms_norm(h)
//   hidden_states = rms_norm(h); logits = lm_head(hidden_states)
// Inputs: input_ids i64[S] and position_ids i64[S] (or i64[3, S] for Qwen3-VL's M-RoPE).
// Each layer's output is marked "layers.N" for `--mark all`.
// With image grids (Qwen3-VL): also pixel_values f32[patches, C*T*P*P]; the vision tower
// (importer/vision_graph.h) runs on it, its image embeds replace the image-pad rows of the
// embedding in order, and DeepStack level j is added at those rows after layer j (inside
// "layers.j", so the layer's mark includes it). Outputs image_embeds and deepstack_embeds too.
#pragma once

#include <memory>

#include "graph/builder.h"
#include "graph/ir.h"
#include "importer/checkpoint.h"
#include "runtime/positions.h"

namespace loopvla {

struct DecoderGraphOptions {
  int64_t seq_bound = 0;  // 0: the config's max_position_embeddings
  bool logits = true;     // add the lm_head and the "logits" output
  std::vector<ImageGrid> image_grids;  // the images the prompt holds (none: the text decoder alone)
};

// The graph keeps the checkpoint (and so its mapped files) alive.
Graph build_decoder_graph(std::shared_ptr<const DecoderCheckpoint> checkpoint, const DecoderGraphOptions& options = {});

// One decoder layer's ops on hidden state `h`, reading weights "model.layers.<index>.*".
// `label` names the nodes ("layers.3"). Returns the new hidden state. Used by the full decoder
// and by the loop conversion, which applies the same layers inside a loop body.
ValueId build_decoder_layer(GraphBuilder& b, const DecoderConfig& config, int64_t index, ValueId h, ValueId positions,
                            const std::string& label);

// Registers every decoder weight of the checkpoint in the graph's weight table (by canonical name).
void add_checkpoint_weights(Graph& graph, const DecoderCheckpoint& checkpoint);

}  // namespace loopvla
