"""Runs `loopvla run` on synth checkpoints with realistic proportions and compares its final hidden
states with the float64 reference (decoder_reference.py): relative L2 error <= 1e-5.

Cases: hidden 256, 8 layers, 8 heads / 2 KV heads, head_dim 64 ("small" preset), 300 tokens;
Qwen3, Qwen2, Llama and Qwen3-VL (with an image of 80 placeholder tokens driving M-RoPE), F32 and BF16.
"""
import argparse
import os
import subprocess
import sys

import numpy as np

import decoder_reference as ref
import safetensors_np

TOLERANCE = 1e-5  # relative L2 on hidden_states; fp32 accumulation vs float64


def relative_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def run_case(loopvla, work, arch, dtype, seed):
    model = os.path.join(work, f"{arch}-{dtype}")
    subprocess.run([loopvla, "synth", "--preset", "small", "--arch", arch, "--dtype", dtype,
                    "--seed", str(seed), "-o", model], check=True, stdout=subprocess.DEVNULL)
    config = ref.load_config(model)
    weights = ref.load_weights(model, config)
    rng = np.random.default_rng(seed)
    inputs = {}
    if arch == "qwen3-vl":
        image_token = config["image_token_id"]
        text = lambda n: rng.integers(0, image_token - 1, n)
        grid = (1, 16, 20)  # 8 x 10 merged tokens
        ids = np.concatenate([text(100), np.full(80, image_token), text(120)])
        positions = ref.mrope_position_ids(ids, image_token, [grid], config["spatial_merge_size"])
        inputs["image_grid_thw"] = np.array([grid])
    else:
        ids = rng.integers(0, config["vocab_size"], 300)
        positions = np.arange(len(ids))
    inputs["input_ids"] = ids
    inputs_path = os.path.join(work, f"{arch}-{dtype}-inputs.safetensors")
    out_path = os.path.join(work, f"{arch}-{dtype}-out.safetensors")
    safetensors_np.write(inputs_path, inputs)
    subprocess.run([loopvla, "run", model, "--inputs", inputs_path, "-o", out_path], check=True, stdout=subprocess.DEVNULL)
    got, _ = safetensors_np.read(out_path)
    hidden, logits = ref.forward(config, weights, ids, positions)
    errors = (relative_l2(got["hidden_states"], hidden), relative_l2(got["logits"], logits))
    ok = errors[0] <= TOLERANCE
    print(f"{'ok  ' if ok else 'FAIL'} {arch:9s} {dtype:5s} hidden rel L2 {errors[0]:.2e}  logits rel L2 {errors[1]:.2e}")
    return ok


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--loopvla", required=True)
    parser.add_argument("--work", required=True)
    args = parser.parse_args()
    os.makedirs(args.work, exist_ok=True)
    results = [run_case(args.loopvla, args.work, arch, dtype, seed)
               for seed, (arch, dtype) in enumerate([(a, d) for a in ("qwen3", "qwen2", "llama", "qwen3-vl")
                                                     for d in ("f32", "bf16")])]
    print(f"{sum(results)} passed, {len(results) - sum(results)} failed")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
