"""Runs `loopvla preprocess` on generated PNG files and compares pixel_values / image_grid_thw with
the PyTorch reference (preprocess_reference.py).

Two references for the resize:
- torch's own F.interpolate(bicubic, antialias=True) on float32 (torchvision's float path): images
  smart_resize leaves unchanged within 1e-6 absolute on pixel_values, resized ones within 1 level
  (1/255 before normalization). loopvla computes torchvision's native uint8 CPU path (int16 weights,
  rounded between the passes), so about 1 value in 6 differs by one level. Camera-like pictures stay
  inside [16, 239]: where an overshoot clips between the passes (the uint8 path clamps its
  intermediate image, the float path does not) the two paths differ by more, as the
  "saturated-edges" case shows (printed, not asserted against the float path);
- a numpy emulation of that uint8 path written from ATen's UpSampleKernel.cpp: within 1e-6 always
  (the same bytes; Debian's torch 1.13 predates the native kernel, so it cannot be run here).
Also printed: torch's bicubic without antialias (a = -0.75, OpenCV INTER_CUBIC's kernel) against the
processor's resize, to show why that filter is not a substitute.
"""
import argparse
import json
import os
import struct
import subprocess
import sys
import zlib

import numpy as np
import torch

import preprocess_reference as ref
import safetensors_np

UNCHANGED_ATOL = 1e-6
RESIZED_LEVELS = 1.0

QWEN3_VL = {"size": {"shortest_edge": 65536, "longest_edge": 16777216}, "patch_size": 16, "merge_size": 2,
            "temporal_patch_size": 2, "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5],
            "rescale_factor": 0.00392156862745098, "do_resize": True, "resample": 3,
            "image_processor_type": "Qwen2VLImageProcessorFast"}


def write_png(path, hwc):
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    h, w, _ = hwc.shape
    raw = b"".join(b"\x00" + hwc[y].tobytes() for y in range(h))
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def camera_like(height, width, seed):
    """A seeded picture with smooth shading, hard-edged objects and sensor-like noise, in [16, 239]."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    image = np.zeros((height, width, 3))
    for c in range(3):
        for _ in range(3):
            fy, fx, phase = rng.uniform(0.5, 4) / height, rng.uniform(0.5, 4) / width, rng.uniform(0, 6.3)
            image[..., c] += 30 * np.sin(2 * np.pi * (fy * y + fx * x) + phase)
    for _ in range(12):
        cy, cx, r = rng.uniform(0, height), rng.uniform(0, width), rng.uniform(0.03, 0.2) * min(height, width)
        mask = (y - cy) ** 2 + (x - cx) ** 2 < r * r if rng.random() < 0.5 else (abs(y - cy) < r) & (abs(x - cx) < 0.6 * r)
        image[mask] += rng.uniform(-90, 90, 3)
    image += rng.normal(0, 4, image.shape)
    return np.clip(np.round(image + 128), 16, 239).astype(np.uint8)


def saturated_edges(height, width, seed):
    """Black and white boxes: every overshoot of the cubic clips at 0 or 255."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width]
    cells = ((y // 7) + (x // 11)) % 2
    image = np.repeat((cells * 255)[..., None], 3, axis=2)
    image[rng.random((height, width)) < 0.02] = 128
    return image.astype(np.uint8)


def make_model_dir(work, name, config):
    path = os.path.join(work, name)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "preprocessor_config.json"), "w") as f:
        json.dump(config, f)
    return path


def level_difference(got, want, params):
    """Max |got - want| in levels (pixel_values * std * 255), the channel taken from each column."""
    p, t = params["patch_size"], params["temporal_patch_size"]
    std = np.repeat(np.array(params["image_std"], dtype=np.float64), t * p * p)
    return float(np.max(np.abs(got - want) * std[None, :] / params["rescale_factor"]))


def run_case(loopvla, work, name, config, shapes, seed, picture=camera_like, check_float_path=True):
    model = make_model_dir(work, name, config)
    params = ref.processor_params(config)
    images, files = [], []
    for i, (h, w) in enumerate(shapes):
        images.append(picture(h, w, seed + i))
        files.append(os.path.join(work, f"{name}-{i}.png"))
        write_png(files[-1], images[-1])
    out = os.path.join(work, f"{name}.safetensors")
    command = [loopvla, "preprocess", model, "-o", out]
    for f in files:
        command += ["--image", f]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    got, _ = safetensors_np.read(out)
    want, grid, resized = ref.preprocess(images, params)
    ok = got["pixel_values"].shape == want.shape and np.array_equal(got["image_grid_thw"], grid)
    unchanged = all(tuple(r.shape[1:]) == s for r, s in zip(resized, shapes))
    if not ok:
        print(f"FAIL {name}: shapes {got['pixel_values'].shape} vs {want.shape}, grids {got['image_grid_thw'].tolist()} vs {grid.tolist()}")
        return False
    abs_err = float(np.max(np.abs(got["pixel_values"] - want)))
    levels = level_difference(got["pixel_values"], want, params)
    ok = abs_err <= UNCHANGED_ATOL if unchanged else levels <= RESIZED_LEVELS + 1e-3
    ok = ok or not check_float_path
    native, _, _ = ref.preprocess(images, params, ref.resize_uint8_native)
    native_err = float(np.max(np.abs(got["pixel_values"] - native)))
    ok = ok and native_err <= UNCHANGED_ATOL
    differing = float(np.mean(np.abs(got["pixel_values"] - want) > 1e-5))
    note = ""
    if not unchanged:
        cubic = [ref.opencv_like_cubic(torch.from_numpy(im).permute(2, 0, 1).contiguous(), *r.shape[1:])
                 for im, r in zip(images, resized)]
        worst = max(int((c.int() - r.int()).abs().max()) for c, r in zip(cubic, resized))
        note = f"; bicubic a=-0.75 without antialias: up to {worst} levels"
    shapes_text = ", ".join(f"{w}x{h}->{r.shape[2]}x{r.shape[1]}" for (h, w), r in zip(shapes, resized))
    print(f"{'ok  ' if ok else 'FAIL'} {name:19s} {shapes_text}: vs uint8-path emulation max abs {native_err:.1e}; "
          f"vs torch float path max abs {abs_err:.2e} = {levels:.3f} levels, {100 * differing:.2f}% of values differ{note}")
    return ok


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--loopvla", required=True)
    parser.add_argument("--work", required=True)
    args = parser.parse_args()
    os.makedirs(args.work, exist_ok=True)
    torch.set_num_threads(1)
    cases = [
        ("unchanged-256", QWEN3_VL, [(256, 256)]),
        ("unchanged-384x224", QWEN3_VL, [(224, 384)]),
        ("upscale-224", QWEN3_VL, [(224, 224)]),
        ("nonsquare-300x200", QWEN3_VL, [(200, 300)]),
        ("defaults-downscale", {}, [(1200, 1600)]),
        ("size-dict-downscale", {"size": {"shortest_edge": 3136, "longest_edge": 200704}}, [(1200, 1600)]),
        ("two-images", QWEN3_VL, [(224, 224), (200, 300)]),
        ("two-images-swapped", QWEN3_VL, [(200, 300), (224, 224)]),
    ]
    results = [run_case(args.loopvla, args.work, name, config, shapes, seed=17)
               for name, config, shapes in cases]
    results.append(run_case(args.loopvla, args.work, "saturated-edges", QWEN3_VL, [(224, 224)], seed=3,
                            picture=saturated_edges, check_float_path=False))
    print(f"{sum(results)} passed, {len(results) - sum(results)} failed")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
