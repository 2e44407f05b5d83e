#!/usr/bin/env python3
"""Inputs for bench/step_2b.sh's control step with camera frames: a loop model's text prompt
(verify --save-inputs) with its first tokens replaced by one vision block per view
(<|vision_start|>, one <|image_pad|> per merged patch, <|vision_end|>), the same length, and
pixel_values for those views (uniform in [-1, 1], as normalized pixels are).

  image_step_inputs.py TEXT_INPUTS OUT --views N --side PATCHES [--patch 16] [--merge 2] [--temporal 2]
"""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "reference"))
import safetensors_np  # noqa: E402

IMAGE_PAD, VISION_START, VISION_END = 151655, 151652, 151653
SPECIAL_IDS = 151643  # Qwen's special tokens (the loop model's action / sufficiency placeholders among them) from here on


def main():
    p = argparse.ArgumentParser()
    p.add_argument("text_inputs")
    p.add_argument("out")
    p.add_argument("--views", type=int, required=True)
    p.add_argument("--side", type=int, required=True, help="patches per image side (grid 1 x side x side)")
    p.add_argument("--patch", type=int, default=16)
    p.add_argument("--merge", type=int, default=2)
    p.add_argument("--temporal", type=int, default=2)
    a = p.parse_args()
    text = safetensors_np.read(a.text_inputs)[0]["input_ids"].astype(np.int64)
    tokens = a.side * a.side // (a.merge * a.merge)
    vision = ([VISION_START] + [IMAGE_PAD] * tokens + [VISION_END]) * a.views
    replaced = text[1:1 + len(vision)]
    if len(vision) + 1 > len(text) or (replaced >= SPECIAL_IDS).any():
        sys.exit(f"image_step_inputs.py: {a.views} views of {tokens} tokens do not fit the text before the "
                 f"{len(text)}-token prompt's placeholders")
    ids = np.concatenate([text[:1], np.array(vision, np.int64), text[1 + len(vision):]])
    patches = a.views * a.side * a.side
    pixels = np.random.default_rng(7).uniform(-1, 1, (patches, 3 * a.temporal * a.patch * a.patch)).astype(np.float32)
    grid = np.array([[1, a.side, a.side]] * a.views, np.int64)
    safetensors_np.write(a.out, {"input_ids": ids, "pixel_values": pixels, "image_grid_thw": grid})


if __name__ == "__main__":
    main()
