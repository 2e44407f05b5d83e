"""PyTorch float64 reference of Qwen3-VL with images, written from transformers'
models/qwen3_vl/modeling_qwen3_vl.py (Qwen3VLVisionModel, Qwen3VLTextModel, Qwen3VLModel.get_rope_index),
not from loopvla's C++ code.

Vision tower (pixel_values [patches, C*T*P*P] in merge-block order, grid_thw [images, 3]):
    x = conv3d(pixel rows) + bilinear(pos_embed grid -> each image's grid, align corners)
    blocks: x += proj(attn_within_frame(rope2d(q), rope2d(k), v));  x += fc2(act(fc1(ln2(x))))
    deepstack_j = merger_j(x after block deepstack_visual_indexes[j])   (LayerNorm after the 2x2 shuffle)
    image_embeds = merger(x)                                           (LayerNorm before the shuffle)
Language model: image-pad embeddings <- image_embeds in order; after decoder layer j < levels the image
rows get deepstack_j added; M-RoPE positions from get_rope_index, interleaved (t, h, w) pairs.
"""
import json
import os

import numpy as np
import torch
import torch.nn.functional as F

import safetensors_np

DT = torch.float64


def load(directory):
    with open(os.path.join(directory, "config.json")) as f:
        config = json.load(f)
    tensors, _ = safetensors_np.read(os.path.join(directory, "model.safetensors"))
    return config, {k: torch.tensor(v, dtype=DT) for k, v in tensors.items()}


# ---- vision tower

def patch_coords(grid_thw, merge):
    """(row, col) of every patch in merge-block order, as rot_pos_emb's pos_ids."""
    coords = []
    for t, h, w in grid_thw:
        rows = torch.arange(h).view(h // merge, merge, 1, 1).expand(h // merge, merge, w // merge, merge)
        cols = torch.arange(w).view(1, 1, w // merge, merge).expand(h // merge, merge, w // merge, merge)
        rows = rows.permute(0, 2, 1, 3).reshape(-1)
        cols = cols.permute(0, 2, 1, 3).reshape(-1)
        coords.append(torch.stack([rows, cols], dim=-1).repeat(t, 1))
    return torch.cat(coords)


def pos_embed_interpolate(table, grid_thw, merge):
    """fast_pos_embed_interpolate: bilinear with aligned corners, 4 corners summed in order."""
    side = int(round(table.shape[0] ** 0.5))
    out = []
    for t, h, w in grid_thw:
        hi = torch.linspace(0, side - 1, h, dtype=table.dtype)
        wi = torch.linspace(0, side - 1, w, dtype=table.dtype)
        hf, wf = hi.long(), wi.long()
        hc, wc = (hf + 1).clamp(max=side - 1), (wf + 1).clamp(max=side - 1)
        dh, dw = (hi - hf)[:, None], (wi - wf)[None, :]
        corner = lambda r, c: table[(r[:, None] * side + c[None, :]).reshape(-1)]
        emb = (corner(hf, wf) * ((1 - dh) * (1 - dw)).reshape(-1, 1) + corner(hf, wc) * ((1 - dh) * dw).reshape(-1, 1)
               + corner(hc, wf) * (dh * (1 - dw)).reshape(-1, 1) + corner(hc, wc) * (dh * dw).reshape(-1, 1))
        emb = emb.repeat(t, 1)
        emb = emb.view(t, h // merge, merge, w // merge, merge, -1).permute(0, 1, 3, 2, 4, 5).reshape(-1, table.shape[1])
        out.append(emb)
    return torch.cat(out)


def rotate_half(x):
    half = x.shape[-1] // 2
    return torch.cat([-x[..., half:], x[..., :half]], dim=-1)


def activation(name):
    if name == "gelu_pytorch_tanh":
        return lambda x: F.gelu(x, approximate="tanh")
    if name == "gelu":
        return F.gelu
    return F.silu


def merger(w, prefix, x, hidden, merge, postshuffle):
    unit = hidden * merge * merge
    if postshuffle:
        x = F.layer_norm(x.reshape(-1, unit), (unit,), w[prefix + "norm.weight"], w[prefix + "norm.bias"], 1e-6)
    else:
        x = F.layer_norm(x, (hidden,), w[prefix + "norm.weight"], w[prefix + "norm.bias"], 1e-6).reshape(-1, unit)
    x = F.gelu(F.linear(x, w[prefix + "linear_fc1.weight"], w[prefix + "linear_fc1.bias"]))
    return F.linear(x, w[prefix + "linear_fc2.weight"], w[prefix + "linear_fc2.bias"])


def vision_forward(config, w, pixel_values, grid_thw):
    """Returns (image_embeds [tokens, out_hidden], [deepstack_j [tokens, out_hidden]]), computed in the
    weights' dtype (float64 as load() gives them; float32 where a caller converted them)."""
    vc = config["vision_config"]
    d, heads, merge = vc["hidden_size"], vc["num_heads"], vc["spatial_merge_size"]
    hd = d // heads
    p = "model.visual."
    dt = w[p + "patch_embed.proj.weight"].dtype
    x = F.linear(torch.as_tensor(pixel_values, dtype=dt), w[p + "patch_embed.proj.weight"].reshape(d, -1), w[p + "patch_embed.proj.bias"])
    x = x + pos_embed_interpolate(w[p + "pos_embed.weight"], grid_thw, merge)
    spatial = hd // 2
    inv = 1.0 / (vc.get("rope_theta", 10000.0) ** (torch.arange(0, spatial, 2, dtype=dt) / spatial))
    coords = patch_coords(grid_thw, merge).to(dt)
    angles = torch.cat([coords[:, 0:1] * inv, coords[:, 1:2] * inv], dim=-1)
    emb = torch.cat([angles, angles], dim=-1)
    cos, sin = emb.cos()[:, None, :], emb.sin()[:, None, :]
    frames = [h * w_ for t, h, w_ in grid_thw for _ in range(t)]
    act = activation(vc.get("hidden_act", "gelu_pytorch_tanh"))
    deepstack = []
    for i in range(vc["depth"]):
        b = f"{p}blocks.{i}."
        y = F.layer_norm(x, (d,), w[b + "norm1.weight"], w[b + "norm1.bias"], 1e-6)
        q, k, v = F.linear(y, w[b + "attn.qkv.weight"], w[b + "attn.qkv.bias"]).reshape(-1, 3, heads, hd).unbind(1)
        q, k = q * cos + rotate_half(q) * sin, k * cos + rotate_half(k) * sin
        outs = []
        for qs, ks, vs in zip(q.split(frames), k.split(frames), v.split(frames)):
            scores = torch.einsum("shd,thd->hst", qs, ks) * hd ** -0.5
            outs.append(torch.einsum("hst,thd->shd", scores.softmax(-1), vs))
        x = x + F.linear(torch.cat(outs).reshape(-1, d), w[b + "attn.proj.weight"], w[b + "attn.proj.bias"])
        y = F.layer_norm(x, (d,), w[b + "norm2.weight"], w[b + "norm2.bias"], 1e-6)
        x = x + F.linear(act(F.linear(y, w[b + "mlp.linear_fc1.weight"], w[b + "mlp.linear_fc1.bias"])),
                         w[b + "mlp.linear_fc2.weight"], w[b + "mlp.linear_fc2.bias"])
        if i in vc["deepstack_visual_indexes"]:
            j = vc["deepstack_visual_indexes"].index(i)
            deepstack.append(merger(w, f"{p}deepstack_merger_list.{j}.", x, d, merge, True))
    return merger(w, p + "merger.", x, d, merge, False), deepstack


# ---- language side

def get_rope_index(config, ids, grid_thw):
    """Qwen3VLModel.get_rope_index for images: [3, S]. Each image follows a vision_start token."""
    merge = config["vision_config"]["spatial_merge_size"]
    image, start_token = config["image_token_id"], config["vision_start_token_id"]
    ids = list(ids)
    pieces, st, cursor, image_index = [], 0, 0, 0
    starts = [i + 1 for i, tok in enumerate(ids) if tok == start_token and i + 1 < len(ids) and ids[i + 1] == image]
    for at in starts:
        text_len = at - cursor
        pieces.append(torch.arange(text_len).view(1, -1).expand(3, -1) + st)
        t, h, w = grid_thw[image_index]
        gh, gw = h // merge, w // merge
        ti = torch.arange(t).view(-1, 1).expand(-1, gh * gw).reshape(-1)
        hi = torch.arange(gh).view(1, -1, 1).expand(t, -1, gw).reshape(-1)
        wi = torch.arange(gw).view(1, 1, -1).expand(t, gh, -1).reshape(-1)
        pieces.append(torch.stack([ti, hi, wi]) + text_len + st)
        st = int(pieces[-1].max()) + 1
        cursor = at + t * gh * gw
        image_index += 1
    if cursor < len(ids):
        pieces.append(torch.arange(len(ids) - cursor).view(1, -1).expand(3, -1) + st)
    return torch.cat(pieces, dim=1)


def rms_norm(x, weight, eps):
    return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + eps) * weight


def text_rope(tc, position_ids, dtype=DT):
    """Interleaved M-RoPE tables (cos, sin), each [S, 1, head_dim], from position_ids [3, S]."""
    hd = tc["head_dim"]
    section = (tc.get("rope_scaling") or tc.get("rope_parameters"))["mrope_section"]
    inv = 1.0 / (tc.get("rope_theta", 10000.0) ** (torch.arange(0, hd, 2, dtype=dtype) / hd))
    freqs = position_ids.to(dtype)[..., None] * inv  # [3, S, hd/2]
    mixed = freqs[0].clone()
    for dim, offset in ((1, 1), (2, 2)):
        mixed[..., offset:section[dim] * 3:3] = freqs[dim, ..., offset:section[dim] * 3:3]
    emb = torch.cat([mixed, mixed], dim=-1)
    return emb.cos()[:, None, :], emb.sin()[:, None, :]


def decoder_layer(tc, w, b, h, cos, sin, causal):
    """One Qwen3-VL text decoder layer (weights under prefix b) on h [S, H]; causal: additive mask."""
    eps, heads, kv, hd = tc["rms_norm_eps"], tc["num_attention_heads"], tc["num_key_value_heads"], tc["head_dim"]
    seq = h.shape[0]
    x = rms_norm(h, w[b + "input_layernorm.weight"], eps)
    q = rms_norm(F.linear(x, w[b + "self_attn.q_proj.weight"]).view(seq, heads, hd), w[b + "self_attn.q_norm.weight"], eps)
    k = rms_norm(F.linear(x, w[b + "self_attn.k_proj.weight"]).view(seq, kv, hd), w[b + "self_attn.k_norm.weight"], eps)
    v = F.linear(x, w[b + "self_attn.v_proj.weight"]).view(seq, kv, hd)
    q, k = q * cos + rotate_half(q) * sin, k * cos + rotate_half(k) * sin
    k, v = k.repeat_interleave(heads // kv, dim=1), v.repeat_interleave(heads // kv, dim=1)
    scores = torch.einsum("shd,thd->hst", q, k) * hd ** -0.5 + causal
    a = torch.einsum("hst,thd->shd", scores.softmax(-1), v).reshape(seq, heads * hd)
    h = h + F.linear(a, w[b + "self_attn.o_proj.weight"])
    x = rms_norm(h, w[b + "post_attention_layernorm.weight"], eps)
    return h + F.linear(F.silu(F.linear(x, w[b + "mlp.gate_proj.weight"])) * F.linear(x, w[b + "mlp.up_proj.weight"]),
                        w[b + "mlp.down_proj.weight"])


def text_forward(config, w, ids, position_ids, image_embeds=None, deepstack=()):
    """Qwen3VLTextModel + lm_head: returns (hidden_states, logits)."""
    tc = config["text_config"]
    eps = tc["rms_norm_eps"]
    p = "model.language_model."
    cos, sin = text_rope(tc, position_ids)
    ids = torch.as_tensor(ids)
    h = w[p + "embed_tokens.weight"][ids].clone()
    rows = torch.nonzero(ids == config["image_token_id"])[:, 0]
    if image_embeds is not None:
        h[rows] = image_embeds
    seq = len(ids)
    causal = torch.full((seq, seq), float("-inf"), dtype=DT).triu(1)
    for i in range(tc["num_hidden_layers"]):
        h = decoder_layer(tc, w, f"{p}layers.{i}.", h, cos, sin, causal)
        if i < len(deepstack):
            h[rows] = h[rows] + deepstack[i]
    hidden = rms_norm(h, w[p + "norm.weight"], eps)
    head = w[p + "embed_tokens.weight"] if config.get("tie_word_embeddings") else w["lm_head.weight"]
    return hidden, hidden @ head.T
