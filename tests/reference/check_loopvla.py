"""Converts synth checkpoints into loop-form models with `loopvla convert`, runs them with
`loopvla run` under every recipe, and compares with the PyTorch reference (loopvla_reference.py):
actions, s, p, r to 1e-5 relative (max abs error over max magnitude), selected iteration and
iterations run exactly.

Configurations: GQA (4 heads / 2 KV heads, 8 heads / 2 KV heads), both sufficiency heads, both mask
kinds, Qwen3 / Qwen3-VL (with visual embeddings) / Llama.
"""
import argparse
import os
import subprocess
import sys

import numpy as np
import torch

import safetensors_np
from loopvla_reference import LoopVLA

TOLERANCE = 1e-5
CONFIGS = [
    # name, synth args, convert args
    ("qwen3-cross-structured", ["--preset", "tiny", "--arch", "qwen3"],
     ["--anchor-layers", "1", "--loop-layers", "2", "--iterations", "5", "--sufficiency-head", "cross_attention"]),
    ("llama-mlp-causal", ["--preset", "tiny", "--arch", "llama"],
     ["--anchor-layers", "2", "--loop-layers", "1", "--iterations", "6", "--sufficiency-head", "mlp", "--mask", "causal"]),
    ("qwen3vl-cross-bidirectional-visual", ["--preset", "tiny", "--arch", "qwen3-vl"],
     ["--anchor-layers", "1", "--loop-layers", "1", "--iterations", "4", "--action-bidirectional", "--visual-tokens", "6",
      "--action-tokens", "4", "--chunk", "4", "--sufficiency-tokens", "2", "--cross-attn-layers", "1"]),
    ("qwen2-mlp-structured", ["--preset", "tiny", "--arch", "qwen2"],
     ["--anchor-layers", "0", "--loop-layers", "2", "--iterations", "3", "--sufficiency-head", "mlp"]),
]
RECIPES = ["fixed:1", "fixed:2", "optimal", "adaptive:0.3", "adaptive:0.68", "adaptive:0.95", "adaptive:1"]


def rel(a, b):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-30)) if b.size else 0.0


def make_inputs(model, work, name, seed):
    config = model.config
    loop = config["loop"]
    hf = config["source"]["hf_config"]
    vocab = hf.get("text_config", hf)["vocab_size"]
    rng = np.random.default_rng(seed)
    text = list(rng.integers(0, vocab - 4, 23))
    visual = None
    ids = text[:5]
    if loop["visual_tokens"]:
        # image of 1 x 4 x 6 patches: 2 x 3 merged = 6 placeholder tokens
        ids += [hf["image_token_id"]] * loop["visual_tokens"]
        visual = rng.standard_normal((loop["visual_tokens"], hf["text_config"]["hidden_size"])).astype(np.float32)
    ids += text[5:] + loop["action_token_ids"] * loop["action_tokens"] + loop["sufficiency_token_ids"] * loop["sufficiency_tokens"]
    ids = np.array(ids)
    tensors = {"input_ids": ids}
    if visual is not None:
        tensors["visual_embeds"] = visual
        tensors["image_grid_thw"] = np.array([[1, 4, 6]])
    path = os.path.join(work, name + "-inputs.safetensors")
    safetensors_np.write(path, tensors)
    return path, ids, visual


def positions_of(model, ids):
    hf = model.config["source"]["hf_config"]
    if "text_config" not in hf:
        return torch.arange(len(ids))
    import decoder_reference
    image = hf["image_token_id"]
    grids = [(1, 4, 6)] if image in ids else []
    return torch.as_tensor(decoder_reference.mrope_position_ids(list(ids), image, grids, 2))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--loopvla", required=True)
    parser.add_argument("--work", required=True)
    args = parser.parse_args()
    os.makedirs(args.work, exist_ok=True)
    passed = failed = 0
    for seed, (name, synth, convert) in enumerate(CONFIGS):
        hf_dir = os.path.join(args.work, name + "-hf")
        model_path = os.path.join(args.work, name + ".safetensors")
        subprocess.run([args.loopvla, "synth", *synth, "--dtype", "f32", "--seed", str(seed), "-o", hf_dir], check=True, stdout=subprocess.DEVNULL)
        subprocess.run([args.loopvla, "convert", hf_dir, "-o", model_path, "--seed", str(seed + 10), *convert], check=True, stdout=subprocess.DEVNULL)
        model = LoopVLA.from_file(model_path)
        inputs, ids, visual = make_inputs(model, args.work, name, seed)
        positions = positions_of(model, ids)
        for recipe in RECIPES:
            if recipe.startswith("fixed:") and int(recipe[6:]) > model.loop["iterations"]:
                continue
            out = os.path.join(args.work, name + "-out.safetensors")
            subprocess.run([args.loopvla, "run", model_path, "--inputs", inputs, "--recipe", recipe, "-o", out], check=True, stdout=subprocess.DEVNULL)
            got, _ = safetensors_np.read(out)
            with torch.no_grad():
                want = model(ids, positions, visual, recipe)
            errors = {k: rel(got[k], want[k].numpy()) for k in ("actions", "halting_s", "halting_p", "remaining", "action", "hidden_states")}
            same = int(got["selected_iteration"]) == want["selected_iteration"] and int(got["iterations_run"]) == want["iterations_run"]
            ok = same and all(e <= TOLERANCE for e in errors.values())
            passed, failed = passed + ok, failed + (not ok)
            worst = max(errors, key=errors.get)
            print(f"{'ok  ' if ok else 'FAIL'} {name:36s} {recipe:13s} n*={int(got['selected_iteration'])}/{want['selected_iteration']} "
                  f"run={int(got['iterations_run'])}/{want['iterations_run']} worst {worst} {errors[worst]:.1e}")
    print(f"{passed} passed, {failed} failed")
    return 0 if failed == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
