"""LoopVLA in PyTorch, loaded from a loopvla loop-form file: an independent reference for the C++
interpreter, and the documented way to bring a converted model into PyTorch for training.

Written from DESIGN.md §5 and the paper's Method section, not from the C++ code:

    h     = embed(input_ids) with image-pad rows <- visual_embeds, action placeholders <- action
            tokens, sufficiency placeholders <- sufficiency tokens
    M     = causal, sufficiency tokens see every sufficiency token, no other token sees one;
            optionally action tokens see each other (mask=structured); or plain causal
    h0    = PALs(h);  h(n) = LoopBlock(h(n-1)), n = 1..N, the same weights every time
    A(n)  = OFT MLP-ResNet on the action tokens of norm(h(n));  s(n) = sufficiency head
    r(1)  = 1, p(n) = s(n) r(n), r(n+1) = r(n) (1 - s(n))
    fixed:k -> A(k); optimal -> argmax p over N; adaptive:θ -> stop at the first n with
    sum p >= θ or max p >= r(n+1), select argmax p over the visited iterations

Usage:
    model = LoopVLA.from_file("policy.safetensors")            # parameters are nn.Parameters
    out = model(input_ids, position_ids, recipe="optimal")     # dict of tensors
    model.save("trained.safetensors")                          # same names, e.g. for --heads
"""
import json
import math
import struct

import numpy as np
import torch
from torch import nn

import safetensors_np

CONTEXT, ACTION, SUFFICIENCY = 0, 1, 2


def read_metadata(path):
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        return json.loads(f.read(n)).get("__metadata__", {})


class LoopVLA(nn.Module):
    def __init__(self, config, tensors, dtype=torch.float64):
        super().__init__()
        self.config = config
        self.loop = config["loop"]
        hf = config["source"]["hf_config"]
        self.arch = hf["architectures"][0]
        self.text = dict(hf.get("text_config", hf))
        self.params = nn.ParameterDict({k.replace(".", "__"): nn.Parameter(torch.tensor(v, dtype=dtype))
                                        for k, v in tensors.items()})

    @classmethod
    def from_file(cls, path, dtype=torch.float64):
        tensors, _ = safetensors_np.read(path)
        return cls(json.loads(read_metadata(path)["loopvla.config"]), tensors, dtype)

    def save(self, path, prefixes=("heads.", "tokens.")):
        safetensors_np.write(path, {k.replace("__", "."): v.detach().numpy() for k, v in self.params.items()
                                    if k.replace("__", ".").startswith(prefixes)})

    def w(self, name):
        return self.params[name.replace(".", "__")]

    def has(self, name):
        return name.replace(".", "__") in self.params

    # ---- decoder pieces -------------------------------------------------------------------
    def rms_norm(self, x, name):
        eps = self.text.get("rms_norm_eps", 1e-6)
        return x * torch.rsqrt((x * x).mean(-1, keepdim=True) + eps) * self.w(name)

    def linear(self, x, name):
        y = x @ self.w(name + ".weight").T
        return y + self.w(name + ".bias") if self.has(name + ".bias") else y

    def rope_angles(self, positions):
        t = self.text
        heads = t["num_attention_heads"]
        d = t.get("head_dim") or t["hidden_size"] // heads
        inv = t.get("rope_theta", 10000.0) ** (-torch.arange(0, d, 2, dtype=torch.float64) / d)
        scaling = t.get("rope_scaling") or {}
        if "mrope_section" not in scaling:
            return positions.double()[:, None] * inv
        sec = scaling["mrope_section"]
        axis = torch.zeros(d // 2, dtype=torch.long)
        if scaling.get("mrope_interleaved"):
            axis[1:sec[1] * 3:3] = 1
            axis[2:sec[2] * 3:3] = 2
        else:
            axis[sec[0]:sec[0] + sec[1]] = 1
            axis[sec[0] + sec[1]:] = 2
        per_axis = positions.double()[:, :, None] * inv  # [3, S, d/2]
        return per_axis[axis, :, torch.arange(d // 2)].T

    @staticmethod
    def rope(x, angles):
        half = x.shape[-1] // 2
        cos, sin = torch.cos(angles)[:, None, :], torch.sin(angles)[:, None, :]
        a, b = x[..., :half], x[..., half:]
        return torch.cat([a * cos - b * sin, b * cos + a * sin], dim=-1)

    def mask(self, types):
        s = types.shape[0]
        i = torch.arange(s)[:, None]
        j = torch.arange(s)[None, :]
        allowed = j <= i
        if self.loop.get("mask", "causal") == "structured":
            ti, tj = types[:, None], types[None, :]
            if self.loop.get("action_bidirectional"):
                allowed = allowed | ((ti == ACTION) & (tj == ACTION))
            allowed = torch.where(tj == SUFFICIENCY, ti == SUFFICIENCY, allowed)
        return allowed

    def layer(self, h, index, angles, allowed):
        t = self.text
        p = f"model.layers.{index}."
        heads, kv = t["num_attention_heads"], t.get("num_key_value_heads", t["num_attention_heads"])
        d = t.get("head_dim") or t["hidden_size"] // heads
        s = h.shape[0]
        x = self.rms_norm(h, p + "input_layernorm.weight")
        q = self.linear(x, p + "self_attn.q_proj").view(s, heads, d)
        k = self.linear(x, p + "self_attn.k_proj").view(s, kv, d)
        v = self.linear(x, p + "self_attn.v_proj").view(s, kv, d)
        if self.has(p + "self_attn.q_norm.weight"):
            q = self.rms_norm(q, p + "self_attn.q_norm.weight")
            k = self.rms_norm(k, p + "self_attn.k_norm.weight")
        q, k = self.rope(q, angles), self.rope(k, angles)
        k, v = k.repeat_interleave(heads // kv, dim=1), v.repeat_interleave(heads // kv, dim=1)
        scores = torch.einsum("shd,thd->hst", q, k) / math.sqrt(d)
        scores = scores.masked_fill(~allowed[None], float("-inf"))
        a = torch.einsum("hst,thd->shd", torch.softmax(scores, dim=-1), v).reshape(s, heads * d)
        h = h + self.linear(a, p + "self_attn.o_proj")
        x = self.rms_norm(h, p + "post_attention_layernorm.weight")
        return h + self.linear(nn.functional.silu(self.linear(x, p + "mlp.gate_proj")) * self.linear(x, p + "mlp.up_proj"),
                               p + "mlp.down_proj")

    # ---- heads --------------------------------------------------------------------------
    def layer_norm(self, x, name):
        return nn.functional.layer_norm(x, x.shape[-1:], self.w(name + ".weight"), self.w(name + ".bias"), eps=1e-5)

    def action_head(self, h_act):
        p = "heads.action"
        x = torch.relu(self.linear(self.layer_norm(h_act, p + ".in_norm"), p + ".in_proj"))
        for b in range(2):
            x = x + torch.relu(self.linear(self.layer_norm(x, f"{p}.blocks.{b}.norm"), f"{p}.blocks.{b}.proj"))
        return self.linear(self.layer_norm(x, p + ".out_norm"), p + ".out_proj")

    def loop_pe(self, n, dim):
        i = torch.arange(dim // 2, dtype=torch.float64)
        angle = n / self.loop["pe_base"] ** (2 * i / dim)
        return torch.stack([torch.sin(angle), torch.cos(angle)], dim=-1).reshape(dim)

    def sufficiency_head(self, h_suf, h_act, n):
        p = "heads.sufficiency"
        if self.loop["sufficiency_head"] == "mlp":
            x = torch.relu(self.layer_norm(self.linear(h_suf[-1:], p + ".fc1"), p + ".norm"))
            return torch.sigmoid(self.linear(x, p + ".fc2")).reshape(())
        hidden = h_suf.shape[-1]
        heads = self.loop["cross_attn_heads"]
        d = hidden // heads
        z = h_suf + self.loop_pe(n, hidden)
        for t in range(self.loop["cross_attn_layers"]):
            l = f"{p}.layers.{t}"
            q = self.linear(self.layer_norm(z, l + ".norm"), l + ".q_proj").view(-1, heads, d)
            k = self.linear(h_act, l + ".k_proj").view(-1, heads, d)
            v = self.linear(h_act, l + ".v_proj").view(-1, heads, d)
            att = torch.softmax(torch.einsum("shd,thd->hst", q, k) / math.sqrt(d), dim=-1)
            z = z + self.linear(torch.einsum("hst,thd->shd", att, v).reshape(-1, hidden), l + ".o_proj")
        x = torch.relu(self.linear(self.layer_norm(z.mean(0), p + ".out_norm"), p + ".fc1"))
        return torch.sigmoid(self.linear(x, p + ".fc2")).reshape(())

    # ---- the policy step ----------------------------------------------------------------
    def forward(self, input_ids, position_ids, visual_embeds=None, recipe=None):
        L = self.loop
        ids = torch.as_tensor(input_ids)
        h = self.w("model.embed_tokens.weight")[ids]
        act_ids, suf_ids = L["action_token_ids"], L["sufficiency_token_ids"]
        act_pos = torch.nonzero(torch.isin(ids, torch.tensor(act_ids)))[:, 0]
        suf_pos = torch.nonzero(torch.isin(ids, torch.tensor(suf_ids)))[:, 0]
        h = h.clone()
        if visual_embeds is not None:
            image = self.config["source"]["hf_config"]["image_token_id"]
            h[torch.nonzero(ids == image)[:, 0]] = torch.as_tensor(visual_embeds, dtype=h.dtype)
        h[act_pos] = self.w("tokens.action")
        h[suf_pos] = self.w("tokens.sufficiency")
        types = torch.zeros_like(ids)
        types[act_pos] = ACTION
        types[suf_pos] = SUFFICIENCY
        allowed = self.mask(types)
        angles = self.rope_angles(torch.as_tensor(position_ids))
        P, Lb, N = L["anchor_layers"], L["loop_layers"], L["iterations"]
        for i in range(P):
            h = self.layer(h, i, angles, allowed)
        kind, k, theta = parse_recipe(recipe or L["recipe"], N)
        actions, s_list, p_list, r = [], [], [], [1.0]
        for n in range(1, N + 1):
            for i in range(P, P + Lb):
                h = self.layer(h, i, angles, allowed)
            hn = self.rms_norm(h, "model.norm.weight") if L["heads_use_final_norm"] else h
            actions.append(self.action_head(hn[act_pos]))
            s = float(self.sufficiency_head(hn[suf_pos], hn[act_pos], n).clamp(0, 1))
            s_list.append(s)
            p_list.append(s * r[-1])
            r.append(r[-1] * (1 - s))
            if kind == "fixed" and n == k:
                break
            if kind == "adaptive" and (sum(p_list) >= theta or max(p_list) >= r[-1]):
                break
        selected = k if kind == "fixed" else int(np.argmax(p_list)) + 1
        stack = torch.stack(actions)
        return {"actions": stack, "halting_s": torch.tensor(s_list), "halting_p": torch.tensor(p_list),
                "remaining": torch.tensor(r), "selected_iteration": selected, "iterations_run": len(s_list),
                "action": stack[selected - 1], "hidden_states": self.rms_norm(h, "model.norm.weight")}


def parse_recipe(text, n):
    if text == "optimal":
        return "optimal", n, None
    if text.startswith("fixed:"):
        return "fixed", int(text[6:]), None
    if text.startswith("adaptive"):
        return "adaptive", n, float(text[9:]) if ":" in text else 0.68
    raise ValueError(text)
