// What a LoopVLA conversion produces (DESIGN.md §5), as options checked up front. Each choice is
// recorded as an IR attribute or in the file's loopvla.config so it is visible and testable.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace loopvla {

struct LoopSpec {
  int64_t anchor_layers = 4;  // P: perceptual anchor layers, kept as they are
  int64_t loop_layers = 3;    // L: layers of the weight-shared loop block
  int64_t iterations = 8;     // N: loop bound
  bool heads = true;          // false: the loop alone (equivalence checks)

  int64_t action_tokens = 8;       // N_act learnable action tokens
  int64_t sufficiency_tokens = 3;  // N_suf learnable sufficiency tokens
  int64_t chunk = 8;               // c future actions; the OFT head maps one action token to one step
  int64_t action_dim = 7;          // J degrees of freedom
  std::string sufficiency_head = "cross_attention";  // cross_attention (paper) | mlp (Direct MLP / StarVLA)
  int64_t cross_attn_layers = 2;   // T
  int64_t cross_attn_heads = 0;    // 0: the decoder's attention heads
  double pe_base = 10000.0;        // loop-index sinusoidal encoding base
  std::string mask = "structured"; // structured (LoopVLA's M) | causal
  bool action_bidirectional = false;
  bool heads_use_final_norm = true;  // apply the decoder's final RMSNorm before both heads
  std::string recipe = "adaptive:0.68";

  // The profile names whose semantics the knobs below default to (profile_spec): `paper` (the
  // paper as DESIGN.md §5 reads it) or `starvla` (the authors' released StarVLA LoopOFT code).
  std::string profile = "paper";
  int64_t action_tap_layer = -1;     // loop-block layer whose output the action head reads; -1: the
                                     // last (the iteration's h(n)); StarVLA: 0 (hidden_states[5::L])
  int64_t sufficiency_sigmoids = 1;  // StarVLA applies sigmoid twice: s = σ(σ(z)), s in (0.5, 0.731)
  std::string selection = "argmax";  // argmax | last (runtime/halting.h)
  bool absorb_remaining = false;     // after the loop the last p absorbs the remaining mass (StarVLA)

  // Placeholder token ids in input_ids; empty means the defaults vocab-2 (action) and vocab-1
  // (sufficiency), unused rows in Qwen vocabularies.
  std::vector<int64_t> action_token_ids;
  std::vector<int64_t> sufficiency_token_ids;
  int64_t visual_tokens = 0;       // image-pad positions replaced by the visual_embeds input
};

// Throws InputError naming the bad combination. `layers` and `hidden` describe the source decoder.
void validate_loop_spec(const LoopSpec& spec, int64_t layers, int64_t hidden, int64_t heads, int64_t vocab);

// The spec a profile's semantics give (flags then override single knobs):
//   paper    the defaults above
//   starvla  4 anchors, causal mask, no final norm before the heads, action head on block layer 0's
//            output, mlp sufficiency head with two sigmoids, recipe remaining:0.5, the last p
//            absorbing the remaining mass, argmax selection; action placeholder 146663 ("🔍"),
//            sufficiency placeholders 140000, 140001, 140002 (vocabulary rows, as LoopOFT appends)
// Throws InputError for an unknown profile.
LoopSpec profile_spec(const std::string& profile);

// Fills in defaults that depend on the source (placeholder ids, cross-attention heads).
LoopSpec resolve_loop_spec(LoopSpec spec, int64_t heads, int64_t vocab);

// The documented head and token tensors, with shapes, for hidden size `hidden`:
//   tokens.action [N_act, H], tokens.sufficiency [N_suf, H]
//   heads.action.{in_norm,out_norm}.{weight,bias}, heads.action.in_proj.{weight,bias} [2H, H],
//   heads.action.blocks.{0,1}.{norm,proj}.*, heads.action.out_proj.{weight [J, 2H], bias [J]}
//   cross_attention: heads.sufficiency.layers.{t}.{norm,q_proj,k_proj,v_proj,o_proj}.*,
//                    heads.sufficiency.out_norm.*, heads.sufficiency.fc1 [H/4, H], fc2 [1, H/4]
//   mlp:             heads.sufficiency.fc1 [H/4, H], heads.sufficiency.norm [H/4], fc2 [1, H/4]
std::vector<std::pair<std::string, std::vector<int64_t>>> head_tensor_shapes(const LoopSpec& spec, int64_t hidden);

}  // namespace loopvla
