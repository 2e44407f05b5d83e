"""PyTorch reference of transformers' Qwen2VLImageProcessorFast (image_processing_qwen2_vl_fast.py,
smart_resize from image_processing_qwen2_vl.py), written from that code; no transformers package
exists here, and Debian's torch 1.13 has no uint8 antialiased bicubic, so the resize is torchvision's
float path: F.interpolate(float32, bicubic, antialias=True), clamp to [0, 255], round, uint8.
That is what torchvision computes on GPU or without native uint8 support; on CPU it resizes uint8
natively (int16 fixed-point weights), which loopvla reproduces: the two differ by at most 1 level.
"""
import math

import numpy as np
import torch
import torch.nn.functional as F

OPENAI_CLIP_MEAN = [0.48145466, 0.4578275, 0.40821073]
OPENAI_CLIP_STD = [0.26862954, 0.26130258, 0.27577711]


def processor_params(config):
    """The fields Qwen2VLImageProcessorFast takes from preprocessor_config.json, with its defaults."""
    size = dict(config.get("size") or {"shortest_edge": 56 * 56, "longest_edge": 28 * 28 * 1280})
    if config.get("min_pixels") is not None:
        size["shortest_edge"] = config["min_pixels"]
    if config.get("max_pixels") is not None:
        size["longest_edge"] = config["max_pixels"]
    return {
        "min_pixels": size["shortest_edge"], "max_pixels": size["longest_edge"],
        "patch_size": config.get("patch_size", 14), "merge_size": config.get("merge_size", 2),
        "temporal_patch_size": config.get("temporal_patch_size", 2),
        "image_mean": config.get("image_mean", OPENAI_CLIP_MEAN), "image_std": config.get("image_std", OPENAI_CLIP_STD),
        "rescale_factor": config.get("rescale_factor", 1 / 255),
    }


def smart_resize(height, width, factor, min_pixels, max_pixels):
    if max(height, width) / min(height, width) > 200:
        raise ValueError("absolute aspect ratio must be smaller than 200")
    h_bar = round(height / factor) * factor
    w_bar = round(width / factor) * factor
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return h_bar, w_bar


def resize_uint8(chw, height, width):
    """torchvision resize_image on a uint8 tensor, float path (see the module docstring)."""
    if (height, width) == tuple(chw.shape[-2:]):
        return chw
    out = F.interpolate(chw[None].to(torch.float32), size=[height, width], mode="bicubic",
                        align_corners=False, antialias=True)[0]
    return out.clamp_(min=0, max=255).round_().to(torch.uint8)


def _keys_cubic(x, a=-0.5):
    x = np.abs(x)
    near = ((a + 2) * x - (a + 3)) * x * x + 1
    far = ((a * x - 5 * a) * x + 8 * a) * x - 4 * a
    return np.where(x < 1, near, np.where(x < 2, far, 0.0))


def _int16_axis_weights(in_size, out_size):
    """ATen's _compute_index_ranges_int16_weights (bicubic, antialias, no align_corners), in numpy."""
    scale = in_size / out_size
    support = 2.0 * scale if scale >= 1.0 else 2.0
    taps = int(math.ceil(support)) * 2 + 1
    invscale = 1.0 / scale if scale >= 1.0 else 1.0
    firsts, weights = [], np.zeros((out_size, taps))
    for i in range(out_size):
        center = scale * (i + 0.5)
        first = max(int(center - support + 0.5), 0)  # int() truncates toward zero, as the C++ cast
        count = min(max(min(int(center + support + 0.5), in_size) - first, 0), taps)
        w = np.array([float(_keys_cubic((j + first - center + 0.5) * invscale)) for j in range(count)])
        total = 0.0
        for v in w:  # summed left to right, as ATen
            total += v
        if total != 0.0:
            w = w / total
        weights[i, :count] = w
        firsts.append((first, count))
    largest = weights.max()
    precision = 0
    while precision < 22 and int(0.5 + largest * (1 << (precision + 1))) < (1 << 15):
        precision += 1
    scaled = weights * (1 << precision)
    fixed = np.where(scaled < 0, np.trunc(-0.5 + scaled), np.trunc(0.5 + scaled)).astype(np.int64)
    return firsts, fixed, precision


def _resize_axis_uint8(plane, out_size, axis):
    """One separable pass over `axis` of an int64 array, int32-style accumulation, clamp to uint8."""
    firsts, fixed, precision = _int16_axis_weights(plane.shape[axis], out_size)
    moved = np.moveaxis(plane, axis, 0)
    out = np.empty((out_size,) + moved.shape[1:], dtype=np.int64)
    for i, (first, count) in enumerate(firsts):
        acc = np.full(moved.shape[1:], 1 << (precision - 1), dtype=np.int64)
        for j in range(count):
            acc += moved[first + j] * fixed[i, j]
        out[i] = np.clip(acc >> precision, 0, 255)
    return np.moveaxis(out, 0, axis)


def resize_uint8_native(chw, height, width):
    """torchvision's CPU path (native uint8 `_upsample_bicubic2d_aa`, PyTorch >= 2.1), emulated from
    ATen's UpSampleKernel.cpp: int16 weights per axis, horizontal pass then vertical, each rounded."""
    x = chw.numpy().astype(np.int64)
    if x.shape[2] != width:
        x = _resize_axis_uint8(x, width, 2)
    if x.shape[1] != height:
        x = _resize_axis_uint8(x, height, 1)
    return torch.from_numpy(x.astype(np.uint8))


def opencv_like_cubic(chw, height, width):
    """For comparison only: bicubic without antialias at a = -0.75 (OpenCV INTER_CUBIC's kernel)."""
    out = F.interpolate(chw[None].to(torch.float32), size=[height, width], mode="bicubic", align_corners=False)[0]
    return out.clamp_(min=0, max=255).round_().to(torch.uint8)


def preprocess(images_hwc, params, resize=resize_uint8):
    """images_hwc: list of uint8 numpy arrays [H, W, 3]; resize: resize_uint8 (torchvision's float
    path) or resize_uint8_native. Returns (pixel_values, image_grid_thw, resized images)."""
    p, m, t = params["patch_size"], params["merge_size"], params["temporal_patch_size"]
    # Fused rescale + normalize (BaseImageProcessorFast._fuse_mean_std_and_rescale_factor).
    mean = torch.tensor(params["image_mean"]) * (1.0 / params["rescale_factor"])
    std = torch.tensor(params["image_std"]) * (1.0 / params["rescale_factor"])
    rows, grids, resized_all = [], [], []
    for hwc in images_hwc:
        chw = torch.from_numpy(np.ascontiguousarray(hwc)).permute(2, 0, 1).contiguous()
        h, w = smart_resize(chw.shape[1], chw.shape[2], p * m, params["min_pixels"], params["max_pixels"])
        resized = chw if (h, w) == tuple(chw.shape[1:]) else resize(chw, h, w)
        resized_all.append(resized)
        image = resized.to(torch.float32).sub(mean.view(-1, 1, 1)).div(std.view(-1, 1, 1))
        patches = image[None]
        if patches.shape[0] % t != 0:
            repeats = patches[-1].unsqueeze(0).repeat(t - 1, 1, 1, 1)
            patches = torch.cat([patches, repeats], dim=0)
        channel = patches.shape[1]
        grid_t, grid_h, grid_w = patches.shape[0] // t, h // p, w // p
        patches = patches.view(grid_t, t, channel, grid_h // m, m, p, grid_w // m, m, p)
        patches = patches.permute(0, 3, 6, 4, 7, 2, 1, 5, 8)
        rows.append(patches.reshape(grid_t * grid_h * grid_w, channel * t * p * p))
        grids.append([grid_t, grid_h, grid_w])
    return torch.cat(rows).numpy(), np.array(grids, dtype=np.int64), resized_all
