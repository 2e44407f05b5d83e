"""Writes a tiny StarVLA LoopOFT training run in the authors' exact on-disk format, plus the tiny
Hugging Face Qwen3-VL directory it claims to be trained from, plus two 224x224 PNG frames.

    OUT_DIR/base/   config.json (Qwen3-VL, 4+L+2 text layers: more than the run holds),
                    preprocessor_config.json (Qwen3-VL-2B's: 224x224 resizes to 256x256),
                    tokenizer.json, tokenizer_config.json (the real Qwen3 ones), model.safetensors
                    (random base weights, NOT the run's: an importer must take every weight from the run)
    OUT_DIR/run/    config.yaml (framework.qwenvl.num_preserved_layers = L, num_loop = N, stop_threshold,
                    datasets.vla_data.CoT_prompt = the LIBERO yaml's, action_model dims, ...),
                    dataset_statistics.json ({"franka": {"action": {mean, std, max, min, q01, q99, mask}, ...}}),
                    checkpoints/steps_<K>_pytorch_model.pt (torch.save of the state dict; lm_head shares
                    embed_tokens' storage) or steps_<K>_model.safetensors (lm_head its own copy),
                    two checkpoints: steps 1000 (decoy weights) and steps 2000 (the run's weights)
    OUT_DIR/images/ primary.png, wrist.png (224x224 RGB, as the LIBERO client sends them)

State-dict keys are those of the authors' LoopOFT module (starvla-loopoft.md §4):
qwen_vl_interface.model.model.visual.*, qwen_vl_interface.model.model.language_model.{embed_tokens,
layers.0..3+L, norm, halting_projector.{0,1,3}}, qwen_vl_interface.model.lm_head.weight, action_model.model.*.

Usage:
    python3 make_starvla_run.py OUT_DIR --layers-per-block L --loops N --dtype bf16|f32 --format pt|safetensors
                                --stop-threshold T [--seed S]
"""
import argparse
import json
import os
import shutil
import struct
import sys

import numpy as np
import torch
import yaml

import png_np

HERE = os.path.dirname(os.path.abspath(__file__))
TOKENIZER_DIR = os.path.join(HERE, "..", "data", "tokenizer-qwen3")
ANCHORS = 4  # hard-coded in the authors' Qwen3VLTextModel
LOOP_PRODUCT = 24  # their assert: num_preserved_layers * num_loop == 24
LIBERO_COT_PROMPT = ("Your task is {instruction}. To identify the key objects for your task. "
                     "Locate their bounding boxes in [x1,y1,x2,y2] format.")
HIDDEN, FFN, HEADS, KV_HEADS, HEAD_DIM, VOCAB = 64, 128, 4, 2, 16, 151936
VISION = {"depth": 3, "hidden_size": 32, "intermediate_size": 64, "num_heads": 2, "in_channels": 3, "patch_size": 16,
          "spatial_merge_size": 2, "temporal_patch_size": 2, "out_hidden_size": HIDDEN, "num_position_embeddings": 64,
          "deepstack_visual_indexes": [0, 1, 2], "hidden_act": "gelu_pytorch_tanh", "model_type": "qwen3_vl"}
ACTION_DIM, CHUNK = 7, 8


def hf_config(text_layers, dtype):
    text = {"model_type": "qwen3_vl_text", "hidden_size": HIDDEN, "intermediate_size": FFN,
            "num_hidden_layers": text_layers, "num_attention_heads": HEADS, "num_key_value_heads": KV_HEADS,
            "head_dim": HEAD_DIM, "hidden_act": "silu", "rms_norm_eps": 1e-6, "vocab_size": VOCAB,
            "max_position_embeddings": 262144, "rope_theta": 5000000.0, "attention_bias": False,
            "rope_scaling": {"rope_type": "default", "mrope_section": [4, 2, 2], "mrope_interleaved": True},
            "tie_word_embeddings": True, "dtype": dtype}
    return {"architectures": ["Qwen3VLForConditionalGeneration"], "model_type": "qwen3_vl",
            "image_token_id": 151655, "video_token_id": 151656, "vision_start_token_id": 151652,
            "vision_end_token_id": 151653, "tie_word_embeddings": True, "text_config": text, "vision_config": VISION}


PREPROCESSOR = {  # Qwen3-VL-2B-Instruct's preprocessor_config.json
    "size": {"longest_edge": 16777216, "shortest_edge": 65536}, "patch_size": 16, "temporal_patch_size": 2,
    "merge_size": 2, "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5],
    "processor_class": "Qwen3VLProcessor", "image_processor_type": "Qwen2VLImageProcessorFast"}


class Init:
    """Seeded random tensors; linear weights scaled by 1/sqrt(fan_in) so 28 layer calls stay tame."""

    def __init__(self, seed):
        self.g = torch.Generator().manual_seed(seed)

    def normal(self, *shape, std=1.0):
        return torch.randn(*shape, generator=self.g) * std

    def linear(self, out_dim, in_dim, gain=1.0):
        return self.normal(out_dim, in_dim, std=gain / in_dim ** 0.5)

    def gain(self, n):
        return 1.0 + self.normal(n, std=0.1)


def vision_weights(init):
    v = VISION
    d, ffn, merge = v["hidden_size"], v["intermediate_size"], v["spatial_merge_size"]
    unit = d * merge * merge
    w = {"patch_embed.proj.weight": init.normal(d, v["in_channels"], v["temporal_patch_size"], v["patch_size"], v["patch_size"],
                                                std=1.0 / (v["in_channels"] * v["temporal_patch_size"] * v["patch_size"] ** 2) ** 0.5),
         "patch_embed.proj.bias": init.normal(d, std=0.1),
         "pos_embed.weight": init.normal(v["num_position_embeddings"], d, std=0.5)}
    for i in range(v["depth"]):
        b = f"blocks.{i}."
        w.update({b + "norm1.weight": init.gain(d), b + "norm1.bias": init.normal(d, std=0.1),
                  b + "norm2.weight": init.gain(d), b + "norm2.bias": init.normal(d, std=0.1),
                  b + "attn.qkv.weight": init.linear(3 * d, d), b + "attn.qkv.bias": init.normal(3 * d, std=0.1),
                  b + "attn.proj.weight": init.linear(d, d, 0.5), b + "attn.proj.bias": init.normal(d, std=0.1),
                  b + "mlp.linear_fc1.weight": init.linear(ffn, d), b + "mlp.linear_fc1.bias": init.normal(ffn, std=0.1),
                  b + "mlp.linear_fc2.weight": init.linear(d, ffn, 0.5), b + "mlp.linear_fc2.bias": init.normal(d, std=0.1)})

    def merger(prefix, norm_dim):
        w.update({prefix + "norm.weight": init.gain(norm_dim), prefix + "norm.bias": init.normal(norm_dim, std=0.1),
                  prefix + "linear_fc1.weight": init.linear(unit, unit), prefix + "linear_fc1.bias": init.normal(unit, std=0.1),
                  prefix + "linear_fc2.weight": init.linear(HIDDEN, unit), prefix + "linear_fc2.bias": init.normal(HIDDEN, std=0.1)})

    merger("merger.", d)  # LayerNorm before the 2x2 shuffle
    for j in range(len(v["deepstack_visual_indexes"])):
        merger(f"deepstack_merger_list.{j}.", unit)  # LayerNorm after it
    return w


def text_weights(init, layers):
    w = {"embed_tokens.weight": init.normal(VOCAB, HIDDEN), "norm.weight": init.gain(HIDDEN)}
    for i in range(layers):
        b = f"layers.{i}."
        w.update({b + "input_layernorm.weight": init.gain(HIDDEN), b + "post_attention_layernorm.weight": init.gain(HIDDEN),
                  b + "self_attn.q_proj.weight": init.linear(HEADS * HEAD_DIM, HIDDEN),
                  b + "self_attn.k_proj.weight": init.linear(KV_HEADS * HEAD_DIM, HIDDEN),
                  b + "self_attn.v_proj.weight": init.linear(KV_HEADS * HEAD_DIM, HIDDEN),
                  b + "self_attn.o_proj.weight": init.linear(HIDDEN, HEADS * HEAD_DIM, 0.5),
                  b + "self_attn.q_norm.weight": init.gain(HEAD_DIM), b + "self_attn.k_norm.weight": init.gain(HEAD_DIM),
                  b + "mlp.gate_proj.weight": init.linear(FFN, HIDDEN), b + "mlp.up_proj.weight": init.linear(FFN, HIDDEN),
                  b + "mlp.down_proj.weight": init.linear(HIDDEN, FFN, 0.5)})
    return w


def halting_weights(init):
    """Linear(H, H/4) . LayerNorm . ReLU . Linear(H/4, 1) . Sigmoid: keys .0, .1, .3. The last linear is
    large enough that its logit swings by several units between iterations, so s = sigmoid(sigmoid(z))
    spans most of (0.5, 0.731)."""
    q = HIDDEN // 4
    return {"halting_projector.0.weight": init.linear(q, HIDDEN, 2.0), "halting_projector.0.bias": init.normal(q, std=0.1),
            "halting_projector.1.weight": init.gain(q), "halting_projector.1.bias": init.normal(q, std=0.1),
            "halting_projector.3.weight": init.linear(1, q, 4.0), "halting_projector.3.bias": init.normal(1, std=0.3)}


def action_weights(init):
    """OFT MLPResNet: hidden 2H, two residual blocks, 7 outputs scaled to reach the [-1, 1] clip."""
    h2 = 2 * HIDDEN
    w = {"layer_norm1.weight": init.gain(HIDDEN), "layer_norm1.bias": init.normal(HIDDEN, std=0.1),
         "fc1.weight": init.linear(h2, HIDDEN), "fc1.bias": init.normal(h2, std=0.1),
         "layer_norm2.weight": init.gain(h2), "layer_norm2.bias": init.normal(h2, std=0.1),
         "fc2.weight": init.linear(ACTION_DIM, h2, 0.6), "fc2.bias": init.normal(ACTION_DIM, std=0.1)}
    for b in range(2):
        p = f"mlp_resnet_blocks.{b}.ffn."
        w.update({p + "0.weight": init.gain(h2), p + "0.bias": init.normal(h2, std=0.1),
                  p + "1.weight": init.linear(h2, h2, 0.5), p + "1.bias": init.normal(h2, std=0.1)})
    return w


def run_state_dict(seed, layers, dtype):
    """The LoopOFT module's state dict, keys as accelerate's get_state_dict writes them."""
    init = Init(seed)
    sd = {}
    sd.update({"qwen_vl_interface.model.model.visual." + k: v for k, v in vision_weights(init).items()})
    lm = "qwen_vl_interface.model.model.language_model."
    sd.update({lm + k: v for k, v in text_weights(init, layers).items()})
    sd.update({lm + k: v for k, v in halting_weights(init).items()})
    sd.update({"action_model.model." + k: v for k, v in action_weights(init).items()})
    sd = {k: v.to(dtype).contiguous() for k, v in sd.items()}
    sd["qwen_vl_interface.model.lm_head.weight"] = sd[lm + "embed_tokens.weight"]  # tied: the same tensor
    return sd


def write_safetensors(path, tensors, metadata=None):
    """torch tensors (F32 or BF16) -> a safetensors file; BF16 as its raw 16-bit patterns."""
    names = {torch.float32: "F32", torch.bfloat16: "BF16"}
    header, chunks, offset = {}, [], 0
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        raw = (t.view(torch.int16) if t.dtype == torch.bfloat16 else t).numpy().tobytes()
        header[name] = {"dtype": names[t.dtype], "shape": list(t.shape), "data_offsets": [offset, offset + len(raw)]}
        chunks.append(raw)
        offset += len(raw)
    if metadata:
        header["__metadata__"] = metadata
    text = json.dumps(header).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text)
        for raw in chunks:
            f.write(raw)


def write_checkpoint(path, state_dict, fmt):
    if fmt == "pt":
        torch.save(state_dict, path)
    else:  # safetensors cannot share storage: the tied lm_head becomes its own copy
        write_safetensors(path, {k: v.clone() for k, v in state_dict.items()}, {"format": "pt"})


def write_base(directory, seed, text_layers, dtype):
    os.makedirs(directory, exist_ok=True)
    torch_dtype = torch.bfloat16 if dtype == "bf16" else torch.float32
    with open(os.path.join(directory, "config.json"), "w") as f:
        json.dump(hf_config(text_layers, "bfloat16" if dtype == "bf16" else "float32"), f, indent=2)
    with open(os.path.join(directory, "preprocessor_config.json"), "w") as f:
        json.dump(PREPROCESSOR, f, indent=2)
    for name in ("tokenizer.json", "tokenizer_config.json"):
        shutil.copyfile(os.path.join(TOKENIZER_DIR, name), os.path.join(directory, name))
    init = Init(seed)
    tensors = {"model.visual." + k: v for k, v in vision_weights(init).items()}
    tensors.update({"model.language_model." + k: v for k, v in text_weights(init, text_layers).items()})
    write_safetensors(os.path.join(directory, "model.safetensors"), {k: v.to(torch_dtype) for k, v in tensors.items()},
                      {"format": "pt"})


def run_config(args, base_dir):
    return {
        "run_id": os.path.basename(os.path.abspath(args.out_dir)), "run_root_dir": os.path.abspath(args.out_dir),
        "seed": args.seed, "trackers": ["jsonl"], "is_debug": False,
        "framework": {
            "name": "LoopOFT", "is_training": True, "use_teacher_llm": False, "use_entropy_loss": False,
            "halting_entropy_weight": 0.0001,
            "qwenvl": {"base_vlm": "loopvlm", "attn_implementation": "eager", "vlm_path": base_dir,
                       "pretrained_weights_path": os.path.join(base_dir, "model.safetensors"),
                       "loop_token_id": 140000, "as_student": True, "num_preserved_layers": args.layers_per_block,
                       "num_loop": args.loops, "stop_threshold": args.stop_threshold,
                       "halting_query_num": 3, "halting_cross_attn_layers": 2},
            "action_model": {"action_model_type": "OFT", "action_dim": ACTION_DIM, "state_dim": 8,
                             "future_action_window_size": CHUNK - 1, "action_horizon": CHUNK,
                             "past_action_window_size": 0, "action_hidden_dim": HIDDEN},
            "teacher_loss_weight": 0.1, "teacher_loss_decay_steps": 1000, "use_loop_effectiveness_loss": False,
            "loop_effectiveness_weight": 1.0, "use_cosine_loss": True, "cosine_loss_weight": 0.01,
            "max_loss_updates": 500, "reduce_in_full_precision": True},
        "datasets": {"vla_data": {
            "dataset_py": "lerobot_datasets", "data_root_dir": "playground/Datasets/LEROBOT_LIBERO_DATA",
            "data_mix": "libero_spatial_no_noops_1.0.0_lerobot", "action_type": "delta_qpos",
            "CoT_prompt": LIBERO_COT_PROMPT, "CoT_answer": "bbox", "default_image_resolution": [3, 224, 224],
            "per_device_batch_size": 16, "load_all_data_for_training": True, "obs": ["image_0"],
            "video_backend": "torchvision_av"}},
        "trainer": {"epochs": 100, "max_train_steps": 2000, "save_interval": 1000, "save_format": args.format,
                    "learning_rate": {"base": 2.5e-05, "qwen_vl_interface": 1.0e-05, "action_model": 1.0e-04},
                    "gradient_accumulation_steps": 1, "enable_mixed_precision_training": True},
    }


def dataset_statistics(seed):
    """LeRobotMixtureDataset.save_dataset_statistics' layout, keyed by the LIBERO embodiment tag."""
    rng = np.random.default_rng(seed)

    def stats(dim, gripper_last):
        low = -rng.uniform(0.3, 1.0, dim)
        high = rng.uniform(0.3, 1.0, dim)
        if gripper_last:
            low[-1], high[-1] = 0.0, 1.0
        span = high - low
        return {"mean": (low + 0.5 * span).tolist(), "std": (0.2 * span).tolist(), "max": high.tolist(),
                "min": low.tolist(), "q01": (low + 0.01 * span).tolist(), "q99": (high - 0.01 * span).tolist()}

    action = stats(ACTION_DIM, True)
    action["mask"] = [True] * (ACTION_DIM - 1) + [False]  # false for the gripper key
    return {"franka": {"action": action, "state": stats(8, False), "num_transitions": 12345, "num_trajectories": 50}}


def test_frames(seed, size=224):
    """Two smooth, different frames with a little noise: gradients, a disc, stripes."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    primary = np.stack([255 * x, 255 * y, 128 + 100 * np.sin(6 * x + 3 * y)], axis=-1)
    primary[(x - 0.6) ** 2 + (y - 0.4) ** 2 < 0.04] = [230, 40, 40]
    wrist = np.stack([128 + 120 * np.cos(9 * y), 255 * (1 - x), 255 * x * y], axis=-1)
    wrist[(np.floor(x * 8) % 2 == 0) & (y > 0.7)] = [20, 200, 60]
    frames = []
    for image in (primary, wrist):
        frames.append(np.clip(image + rng.normal(0, 6, image.shape), 0, 255).round().astype(np.uint8))
    return frames


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out_dir")
    parser.add_argument("--layers-per-block", type=int, required=True, help="L = framework.qwenvl.num_preserved_layers")
    parser.add_argument("--loops", type=int, required=True, help="N = framework.qwenvl.num_loop")
    parser.add_argument("--dtype", choices=("bf16", "f32"), required=True)
    parser.add_argument("--format", choices=("pt", "safetensors"), required=True)
    parser.add_argument("--stop-threshold", type=float, required=True)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.layers_per_block < 1 or args.layers_per_block * args.loops != LOOP_PRODUCT:
        sys.exit(f"make_starvla_run: --layers-per-block {args.layers_per_block} x --loops {args.loops} must be "
                 f"{LOOP_PRODUCT} (the authors' Qwen3VLTextModel asserts num_preserved_layers * num_loop == 24)")

    layers = ANCHORS + args.layers_per_block
    base_dir = os.path.abspath(os.path.join(args.out_dir, "base"))
    run_dir = os.path.join(args.out_dir, "run")
    os.makedirs(os.path.join(run_dir, "checkpoints"), exist_ok=True)
    write_base(base_dir, args.seed + 1000, layers + 2, args.dtype)

    dtype = torch.bfloat16 if args.dtype == "bf16" else torch.float32
    suffix = "pytorch_model.pt" if args.format == "pt" else "model.safetensors"
    # The highest step holds the run's weights; the earlier one is a decoy with other weights.
    for step, seed in ((1000, args.seed + 2000), (2000, args.seed)):
        write_checkpoint(os.path.join(run_dir, "checkpoints", f"steps_{step}_{suffix}"),
                         run_state_dict(seed, layers, dtype), args.format)
    with open(os.path.join(run_dir, "config.yaml"), "w") as f:
        yaml.safe_dump(run_config(args, base_dir), f, sort_keys=False, allow_unicode=True)
    with open(os.path.join(run_dir, "dataset_statistics.json"), "w") as f:
        json.dump(dataset_statistics(args.seed), f, indent=2)
    images = os.path.join(args.out_dir, "images")
    os.makedirs(images, exist_ok=True)
    for name, frame in zip(("primary.png", "wrist.png"), test_frames(args.seed)):
        png_np.write(os.path.join(images, name), frame)
    print(f"make_starvla_run: {run_dir} (L={args.layers_per_block}, N={args.loops}, {args.dtype}, {args.format}, "
          f"stop_threshold={args.stop_threshold}), base {base_dir}")


if __name__ == "__main__":
    main()
