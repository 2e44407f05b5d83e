"""Float64 reference of the decoders loopvla imports, written from the architecture descriptions
(Llama / Qwen2 / Qwen3 / Qwen3-VL text decoder), not from the C++ code.

    h = embed[ids]
    each layer:  x = rmsnorm(h);  q, k, v = x Wq^T (+bq), x Wk^T (+bk), x Wv^T (+bv)
                 Qwen3: q, k = rmsnorm_per_head(q), rmsnorm_per_head(k)
                 q, k = rope(q), rope(k)            rotate-half convention
                 h = h + (causal softmax(q k^T / sqrt(d)) v) Wo^T
                 x = rmsnorm(h);  h = h + (silu(x Wg^T) * (x Wu^T)) Wd^T
    hidden_states = rmsnorm(h);  logits = hidden_states Wlm^T
"""
import json
import os

import numpy as np

import safetensors_np


def load_config(directory):
    with open(os.path.join(directory, "config.json")) as f:
        config = json.load(f)
    arch = config["architectures"][0]
    text = dict(config["text_config"]) if "text_config" in config else dict(config)
    text.setdefault("tie_word_embeddings", config.get("tie_word_embeddings", False))
    text["arch"] = arch
    text["image_token_id"] = config.get("image_token_id")
    text["spatial_merge_size"] = config.get("vision_config", {}).get("spatial_merge_size", 2)
    return text


def load_weights(directory, config):
    tensors, _ = safetensors_np.read(os.path.join(directory, "model.safetensors"))
    prefix = "model.language_model." if config["arch"] == "Qwen3VLForConditionalGeneration" else "model."
    return {("model." + k[len(prefix):] if k.startswith(prefix) else k): v for k, v in tensors.items()}


def rms_norm(x, weight, eps):
    return x / np.sqrt(np.mean(x * x, axis=-1, keepdims=True) + eps) * weight


def rope_position_ids(ids, config):
    """[3, S] for M-RoPE (Qwen3-VL get_rope_index for images, one grid per placeholder run), else [S]."""
    if "mrope_section" not in (config.get("rope_scaling") or {}):
        return np.arange(len(ids))
    raise ValueError("M-RoPE positions need image grids; use mrope_position_ids")


def mrope_position_ids(ids, image_token_id, grids, merge):
    rows = [[], [], []]
    start, i, image = 0, 0, 0
    while i < len(ids):
        if ids[i] != image_token_id:
            for r in rows:
                r.append(start)
            start += 1
            i += 1
            continue
        t, h, w = grids[image]
        gh, gw = h // merge, w // merge
        top = start
        for ti in range(t):
            for hi in range(gh):
                for wi in range(gw):
                    rows[0].append(start + ti)
                    rows[1].append(start + hi)
                    rows[2].append(start + wi)
                    top = max(top, start + ti, start + hi, start + wi)
        i += t * gh * gw
        start = top + 1
        image += 1
    return np.array(rows)


def rope_angles(positions, config):
    """Angles [S, head_dim/2] per rotary pair."""
    head_dim = config.get("head_dim") or config["hidden_size"] // config["num_attention_heads"]
    theta = config.get("rope_theta", 10000.0)
    inv_freq = theta ** (-np.arange(0, head_dim, 2, dtype=np.float64) / head_dim)
    scaling = config.get("rope_scaling") or {}
    if positions.ndim == 1:
        return positions[:, None] * inv_freq[None, :]
    section = scaling["mrope_section"]
    axis = np.zeros(head_dim // 2, dtype=np.int64)  # which of t, h, w drives each pair
    if scaling.get("mrope_interleaved"):
        for dim, offset in ((1, 1), (2, 2)):
            axis[offset:section[dim] * 3:3] = dim
    else:
        axis[section[0]:section[0] + section[1]] = 1
        axis[section[0] + section[1]:] = 2
    per_axis = positions[:, :, None] * inv_freq[None, None, :]  # [3, S, pairs]
    return np.take_along_axis(per_axis, axis[None, None, :].repeat(positions.shape[1], axis=1), axis=0)[0]


def apply_rope(x, angles):
    """x [S, heads, d]; rotate-half: pairs (i, i + d/2)."""
    half = x.shape[-1] // 2
    cos, sin = np.cos(angles)[:, None, :], np.sin(angles)[:, None, :]
    a, b = x[..., :half], x[..., half:]
    return np.concatenate([a * cos - b * sin, b * cos + a * sin], axis=-1)


def attention(q, k, v):
    """Causal GQA: q [S, Hq, d], k/v [S, Hkv, d] -> [S, Hq, d]."""
    seq, q_heads, d = q.shape
    group = q_heads // k.shape[1]
    k = np.repeat(k, group, axis=1)
    v = np.repeat(v, group, axis=1)
    scores = np.einsum("shd,thd->hst", q, k) / np.sqrt(d)
    scores = np.where(np.tril(np.ones((seq, seq), dtype=bool))[None], scores, -np.inf)
    scores = np.exp(scores - scores.max(axis=-1, keepdims=True))
    probs = scores / scores.sum(axis=-1, keepdims=True)
    return np.einsum("hst,thd->shd", probs, v)


def forward(config, w, ids, positions):
    """Returns (hidden_states, logits) in float64."""
    eps = config.get("rms_norm_eps", 1e-6)
    heads = config["num_attention_heads"]
    kv_heads = config.get("num_key_value_heads", heads)
    head_dim = config.get("head_dim") or config["hidden_size"] // heads
    qk_norm = config["arch"] in ("Qwen3ForCausalLM", "Qwen3VLForConditionalGeneration")
    angles = rope_angles(positions, config)
    seq = len(ids)

    def proj(x, name):
        y = x @ w[name + ".weight"].T
        return y + w[name + ".bias"] if name + ".bias" in w else y

    h = w["model.embed_tokens.weight"][ids]
    for i in range(config["num_hidden_layers"]):
        p = f"model.layers.{i}."
        x = rms_norm(h, w[p + "input_layernorm.weight"], eps)
        q = proj(x, p + "self_attn.q_proj").reshape(seq, heads, head_dim)
        k = proj(x, p + "self_attn.k_proj").reshape(seq, kv_heads, head_dim)
        v = proj(x, p + "self_attn.v_proj").reshape(seq, kv_heads, head_dim)
        if qk_norm:
            q = rms_norm(q, w[p + "self_attn.q_norm.weight"], eps)
            k = rms_norm(k, w[p + "self_attn.k_norm.weight"], eps)
        a = attention(apply_rope(q, angles), apply_rope(k, angles), v).reshape(seq, heads * head_dim)
        h = h + proj(a, p + "self_attn.o_proj")
        x = rms_norm(h, w[p + "post_attention_layernorm.weight"], eps)
        gate = proj(x, p + "mlp.gate_proj")
        h = h + proj(gate / (1 + np.exp(-gate)) * proj(x, p + "mlp.up_proj"), p + "mlp.down_proj")
    hidden = rms_norm(h, w["model.norm.weight"], eps)
    head = w["model.embed_tokens.weight"] if config["tie_word_embeddings"] else w["lm_head.weight"]
    return hidden, hidden @ head.T
