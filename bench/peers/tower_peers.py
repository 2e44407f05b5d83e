"""The Qwen3-VL vision tower on two 256x256 views at Qwen3-VL-2B's shapes (24 blocks, 1024 wide, 16
heads, FFN 4096, patch 16, merge 2, DeepStack [5, 11, 17]; about 2 x 155 GFLOP), loopvla's
interpreter against PyTorch fp32 and bf16 (Debian's python3-torch, oneDNN for bf16), same inputs,
same machine, one after another. Driven by bench/tower_peers.sh, which writes the checkpoint.

loopvla's tower time is bench_tower's: in process after the load, a run with the images minus a
text-only run of the same length on the same model (the decoder is the same in both), medians.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "reference"))
import safetensors_np  # noqa: E402
import vision_reference as ref  # noqa: E402

IMAGE_PAD, VISION_START, VISION_END = 151655, 151652, 151653


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--loopvla", required=True)
    p.add_argument("--bench-tower", required=True, help="build/bench/bench_tower")
    p.add_argument("--model", required=True)
    p.add_argument("--work", required=True)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    config, w = ref.load(a.model)
    vc = config["vision_config"]
    side = 256 // vc["patch_size"]
    grid = np.array([[1, side, side], [1, side, side]], dtype=np.int64)
    rows = int(grid[:, 0] @ (grid[:, 1] * grid[:, 2]))
    width = vc["in_channels"] * vc["temporal_patch_size"] * vc["patch_size"] ** 2
    rng = np.random.default_rng(5)
    pixels = rng.uniform(-1, 1, (rows, width)).astype(np.float32)
    tokens = rows // vc["spatial_merge_size"] ** 2 // 2
    ids = [1, 2] + ([VISION_START] + [IMAGE_PAD] * tokens + [VISION_END]) * 2 + [3, 4]
    text = [1, 2] + [5] * (len(ids) - 4) + [3, 4]
    with_images = os.path.join(a.work, "images.safetensors")
    safetensors_np.write(with_images, {"pixel_values": pixels, "image_grid_thw": grid, "input_ids": np.array(ids, np.int64)})
    text_only = os.path.join(a.work, "text.safetensors")
    safetensors_np.write(text_only, {"input_ids": np.array(text, np.int64)})
    out = os.path.join(a.work, "out.safetensors")

    # loopvla: in-process (bench_tower), so the model load is not timed; the tower is the difference
    # between a run with the images and a text-only run of the same length.
    done = subprocess.run([a.bench_tower, a.model, with_images, text_only, str(a.runs), str(a.threads)], check=True, capture_output=True, text=True)
    timing = json.loads(done.stdout.strip().splitlines()[-1])
    subprocess.run([a.loopvla, "run", a.model, "--threads", str(a.threads), "-o", out, "--inputs", with_images, "--outputs", "image_embeds,deepstack_embeds"],
                   check=True, stdout=subprocess.DEVNULL)
    ours = safetensors_np.read(out)[0]
    results = {"loopvla-f32 (interpreter, f32 math over bf16 weights)": timing["tower_s"]}
    print(f"  loopvla: with images {timing['with_images_s']:.2f} s, text-only {timing['text_only_s']:.2f} s (the decoder, {len(ids)} tokens)")
    done = subprocess.run([a.bench_tower, a.model, with_images, text_only, str(a.runs), str(a.threads), "bf16"], check=True, capture_output=True, text=True)
    timing = json.loads(done.stdout.strip().splitlines()[-1])
    results["loopvla-bf16 (interpreter, --precision bf16: the bf16 GEMM)"] = timing["tower_s"]
    print(f"  loopvla bf16: with images {timing['with_images_s']:.2f} s, text-only {timing['text_only_s']:.2f} s")

    for name, dtype in (("torch-f32", torch.float32), ("torch-bf16", torch.bfloat16)):
        weights = {k: v.to(dtype) for k, v in w.items() if k.startswith("model.visual.")}
        x = torch.from_numpy(pixels).to(dtype)
        g = torch.from_numpy(grid)
        runs = []
        with torch.no_grad():
            for _ in range(a.runs + 1):
                start = time.perf_counter()
                embeds, deepstack = ref.vision_forward(config, weights, x, g)
                runs.append(time.perf_counter() - start)
        results[name] = statistics.median(runs[1:])
        e = embeds.float().numpy()
        err = float(np.abs(e - ours["image_embeds"]).max() / np.abs(e).max())
        print(f"  {name}: image_embeds relative error vs loopvla {err:.2e}")

    flops = 2 * 155e9
    peer = results["torch-bf16"]
    print(f"\nQwen3-VL-2B vision tower, two 256x256 views ({rows} patches), {a.threads} threads; median of {a.runs} after one warm-up")
    print(f"{'runner':56s} {'s':>8s} {'GFLOP/s':>8s} {'vs torch-f32':>13s} {'vs torch-bf16':>14s}")
    for name, t in results.items():
        print(f"{name:56s} {t:8.2f} {flops / t / 1e9:8.1f} {results['torch-f32'] / t:12.2f}x {peer / t:13.2f}x")
    print(json.dumps({k: round(v, 4) for k, v in results.items()}))


if __name__ == "__main__":
    main()
