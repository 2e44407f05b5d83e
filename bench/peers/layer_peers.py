#!/usr/bin/python3
"""The Python side of bench/peers.sh: one Qwen3 decoder layer (+ the final RMSNorm) written out for
its peers, with the weights of a loopvla synth checkpoint.

  layer_peers.py prepare MODEL_DIR WORK S...     inputs x_S.f32 (+ cos/sin/mask) and WORK/layer.onnx
  layer_peers.py torch MODEL_DIR WORK S DTYPE RUNS WARMUP THREADS   prints one JSON line
  layer_peers.py table RESULTS.jsonl WORK        the table and the numerical agreement

Only Debian python3-* packages: numpy, onnx (prepare), torch (torch). Raw little-endian f32 files
carry the inputs and outputs between runners: x_S.f32 [S, H] is every runner's layer input, and
out_<runner>_S.f32 [S, H] its output (final_norm(layer(x))).

The layer (as transformers' Qwen3 / Qwen3-VL text decoder): h = x + o(attn(rope(qn(q(n1 x))),
rope(kn(k(n1 x))), v(n1 x))); y = h + down(silu(gate(n2 h)) * up(n2 h)); out = rms(y) * final_norm;
RMSNorm eps from the config, qk-norm over head_dim, rotate-half RoPE at positions 0..S-1 with the
config's theta (for M-RoPE with equal t/h/w positions this is the 1-D RoPE), causal mask, GQA.
"""
import json
import mmap
import os
import resource
import struct
import sys
import time

import numpy as np


# ---- weights -------------------------------------------------------------------------------

def read_safetensors(path, names):
    """{name: float32 array} for the named tensors only (the file is mapped, not read whole)."""
    with open(path, "rb") as f:
        m = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    (n,) = struct.unpack("<Q", m[:8])
    header = json.loads(m[8:8 + n])
    base = 8 + n
    out = {}
    for name in names:
        info = header[name]
        begin, end = info["data_offsets"]
        raw = m[base + begin:base + end]
        if info["dtype"] == "BF16":
            a = (np.frombuffer(raw, dtype=np.uint16).astype(np.uint32) << 16).view(np.float32)
        elif info["dtype"] == "F16":
            a = np.frombuffer(raw, dtype=np.float16).astype(np.float32)
        elif info["dtype"] == "F32":
            a = np.frombuffer(raw, dtype=np.float32).copy()
        else:
            raise SystemExit(f"{path}: {name} is {info['dtype']}, not a float tensor")
        out[name] = a.reshape(info["shape"])
    m.close()
    return out


def load_config(model_dir):
    with open(os.path.join(model_dir, "config.json")) as f:
        c = json.load(f)
    t = c.get("text_config", c)
    rope = t.get("rope_theta", (t.get("rope_scaling") or {}).get("rope_theta", 1e6))
    return {
        "hidden": t["hidden_size"], "heads": t["num_attention_heads"], "kv_heads": t["num_key_value_heads"],
        "head_dim": t.get("head_dim", t["hidden_size"] // t["num_attention_heads"]),
        "ffn": t["intermediate_size"], "eps": t["rms_norm_eps"], "theta": float(rope),
    }


WEIGHTS = {
    "ln1": "input_layernorm.weight", "q": "self_attn.q_proj.weight", "k": "self_attn.k_proj.weight",
    "v": "self_attn.v_proj.weight", "qn": "self_attn.q_norm.weight", "kn": "self_attn.k_norm.weight",
    "o": "self_attn.o_proj.weight", "ln2": "post_attention_layernorm.weight",
    "gate": "mlp.gate_proj.weight", "up": "mlp.up_proj.weight", "down": "mlp.down_proj.weight",
}


def load_layer(model_dir):
    """The first decoder layer's weights and the final norm, as float32 ([N, K] for linears)."""
    path = os.path.join(model_dir, "model.safetensors")
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        keys = json.loads(f.read(n)).keys()
    prefix = next(p for p in ("model.language_model.layers.0.", "model.layers.0.")
                  if any(k.startswith(p) for k in keys))
    final = next(k for k in ("model.language_model.norm.weight", "model.norm.weight") if k in keys)
    names = {short: prefix + long for short, long in WEIGHTS.items()}
    names["final"] = final
    t = read_safetensors(path, names.values())
    return {short: t[name] for short, name in names.items()}


def flops(c, s):
    """2*S*(linear params) + causal attention 2*S*S*heads*head_dim (QK^T and PV, half the square)."""
    linear = c["hidden"] * (c["heads"] + 2 * c["kv_heads"]) * c["head_dim"] + c["heads"] * c["head_dim"] * c["hidden"] \
        + 3 * c["hidden"] * c["ffn"]
    return 2 * s * linear + 4 * s * s * c["heads"] * c["head_dim"] / 2, 2 * s * linear


def rope_tables(c, s):
    d = c["head_dim"]
    inv = 1.0 / (c["theta"] ** (np.arange(0, d, 2, dtype=np.float64) / d))
    f = np.outer(np.arange(s, dtype=np.float64), inv)
    emb = np.concatenate([f, f], axis=1)
    return np.cos(emb).astype(np.float32), np.sin(emb).astype(np.float32)


def causal_mask(s):
    return np.triu(np.full((s, s), -np.inf, dtype=np.float32), 1)


# ---- prepare: inputs and the ONNX graph -------------------------------------------------------

def onnx_graph(c, w, path):
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, inits = [], []
    counter = [0]

    def name(base):
        counter[0] += 1
        return f"{base}_{counter[0]}"

    def const(base, array):
        n = name(base)
        inits.append(numpy_helper.from_array(np.asarray(array), n))
        return n

    def op(kind, inputs, **attrs):
        out = name(kind.lower())
        nodes.append(helper.make_node(kind, inputs, [out], **attrs))
        return out

    eps = const("eps", np.array(c["eps"], dtype=np.float32))

    def rms(x, gamma):
        ms = op("ReduceMean", [op("Mul", [x, x])], axes=[-1], keepdims=1)
        return op("Mul", [op("Div", [x, op("Sqrt", [op("Add", [ms, eps])])]), const("gamma", gamma)])

    def linear(x, weight):
        return op("MatMul", [x, const("w", np.ascontiguousarray(weight.T))])

    H, KV, D = c["heads"], c["kv_heads"], c["head_dim"]
    half = D // 2
    cos = op("Unsqueeze", ["cos", const("axis1", np.array([1], dtype=np.int64))])
    sin = op("Unsqueeze", ["sin", const("axis1", np.array([1], dtype=np.int64))])
    lo = const("lo", np.array([0], dtype=np.int64))
    mid = const("mid", np.array([half], dtype=np.int64))
    hi = const("hi", np.array([D], dtype=np.int64))
    last = const("last", np.array([-1], dtype=np.int64))

    def rope(x):
        x1 = op("Slice", [x, lo, mid, last])
        x2 = op("Slice", [x, mid, hi, last])
        rotated = op("Concat", [op("Neg", [x2]), x1], axis=-1)
        return op("Add", [op("Mul", [x, cos]), op("Mul", [rotated, sin])])

    def heads(x, n):
        return op("Reshape", [x, const("shape", np.array([-1, n, D], dtype=np.int64))])

    def repeat_kv(x):  # [KV, S, D] -> [H, S, D], query head h reads kv head h // (H / KV)
        e = op("Expand", [op("Unsqueeze", [x, const("axis1", np.array([1], dtype=np.int64))]),
                          const("rep", np.array([1, H // KV, 1, 1], dtype=np.int64))])
        return op("Reshape", [e, const("shape", np.array([H, -1, D], dtype=np.int64))])

    n1 = rms("x", w["ln1"])
    q = rope(rms(heads(linear(n1, w["q"]), H), w["qn"]))
    k = rope(rms(heads(linear(n1, w["k"]), KV), w["kn"]))
    v = heads(linear(n1, w["v"]), KV)
    qt = op("Transpose", [q], perm=[1, 0, 2])
    kt = repeat_kv(op("Transpose", [k], perm=[1, 0, 2]))
    vt = repeat_kv(op("Transpose", [v], perm=[1, 0, 2]))
    scores = op("Mul", [op("MatMul", [qt, op("Transpose", [kt], perm=[0, 2, 1])]),
                        const("scale", np.array(1.0 / np.sqrt(D), dtype=np.float32))])
    probs = op("Softmax", [op("Add", [scores, "mask"])], axis=-1)
    attn = op("Reshape", [op("Transpose", [op("MatMul", [probs, vt])], perm=[1, 0, 2]),
                          const("shape", np.array([-1, H * D], dtype=np.int64))])
    h = op("Add", ["x", linear(attn, w["o"])])
    n2 = rms(h, w["ln2"])
    g = linear(n2, w["gate"])
    mlp = linear(op("Mul", [op("Mul", [g, op("Sigmoid", [g])]), linear(n2, w["up"])]), w["down"])
    y = op("Add", [h, mlp])
    nodes.append(helper.make_node("Identity", [rms(y, w["final"])], ["out"]))

    f32 = TensorProto.FLOAT
    graph = helper.make_graph(
        nodes, "qwen3_layer",
        [helper.make_tensor_value_info("x", f32, ["S", c["hidden"]]),
         helper.make_tensor_value_info("cos", f32, ["S", D]), helper.make_tensor_value_info("sin", f32, ["S", D]),
         helper.make_tensor_value_info("mask", f32, ["S", "S"])],
        [helper.make_tensor_value_info("out", f32, ["S", c["hidden"]])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="loopvla bench/peers")
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)


def prepare(model_dir, work, seqs):
    c = load_config(model_dir)
    rng = np.random.default_rng(1234)
    for s in seqs:
        rng.standard_normal((s, c["hidden"]), dtype=np.float32).tofile(os.path.join(work, f"x_{s}.f32"))
        cos, sin = rope_tables(c, s)
        cos.tofile(os.path.join(work, f"cos_{s}.f32"))
        sin.tofile(os.path.join(work, f"sin_{s}.f32"))
        causal_mask(s).tofile(os.path.join(work, f"mask_{s}.f32"))
    onnx_path = os.path.join(work, "layer.onnx")
    sources = [os.path.join(model_dir, "model.safetensors"), os.path.abspath(__file__)]
    if not os.path.exists(onnx_path) or any(os.path.getmtime(f) > os.path.getmtime(onnx_path) for f in sources):
        onnx_graph(c, load_layer(model_dir), onnx_path)
    json.dump(c, open(os.path.join(work, "config.json"), "w"))


# ---- PyTorch ------------------------------------------------------------------------------------

def run_torch(model_dir, work, s, dtype_name, runs, warmup, threads):
    import torch

    torch.set_num_threads(threads)
    dtype = {"f32": torch.float32, "bf16": torch.bfloat16}[dtype_name]
    c = load_config(model_dir)
    w = {k: torch.from_numpy(np.ascontiguousarray(v)).to(dtype) for k, v in load_layer(model_dir).items()}
    H, KV, D, eps = c["heads"], c["kv_heads"], c["head_dim"], c["eps"]
    x = torch.from_numpy(np.fromfile(os.path.join(work, f"x_{s}.f32"), dtype=np.float32).reshape(s, c["hidden"])).to(dtype)
    cos_np, sin_np = rope_tables(c, s)
    cos = torch.from_numpy(cos_np).to(dtype)[:, None, :]
    sin = torch.from_numpy(sin_np).to(dtype)[:, None, :]
    mask = torch.from_numpy(causal_mask(s))
    F = torch.nn.functional
    sdpa = getattr(F, "scaled_dot_product_attention", None)

    def rms(t, gamma):  # as transformers: in f32, then back to the compute dtype
        t32 = t.float()
        t32 = t32 * torch.rsqrt(t32.pow(2).mean(-1, keepdim=True) + eps)
        return gamma * t32.to(dtype)

    def rot(t):
        return torch.cat((-t[..., D // 2:], t[..., :D // 2]), dim=-1)

    def layer(x):
        n1 = rms(x, w["ln1"])
        q = rms(F.linear(n1, w["q"]).view(s, H, D), w["qn"])
        k = rms(F.linear(n1, w["k"]).view(s, KV, D), w["kn"])
        v = F.linear(n1, w["v"]).view(s, KV, D)
        q = (q * cos + rot(q) * sin).transpose(0, 1)
        k = (k * cos + rot(k) * sin).transpose(0, 1).repeat_interleave(H // KV, dim=0)
        v = v.transpose(0, 1).repeat_interleave(H // KV, dim=0)
        if sdpa is not None:
            attn = sdpa(q, k, v, is_causal=True)
        else:  # torch < 2.0: transformers' eager attention (softmax in f32)
            scores = torch.matmul(q, k.transpose(1, 2)) * (1.0 / D ** 0.5) + mask
            attn = torch.matmul(torch.softmax(scores, dim=-1, dtype=torch.float32).to(dtype), v)
        attn = attn.transpose(0, 1).reshape(s, H * D)
        h = x + F.linear(attn, w["o"])
        n2 = rms(h, w["ln2"])
        y = h + F.linear(F.silu(F.linear(n2, w["gate"])) * F.linear(n2, w["up"]), w["down"])
        return rms(y, w["final"])

    ms = []
    with torch.inference_mode():
        for i in range(warmup + runs):
            t0 = time.perf_counter()
            out = layer(x)
            t = (time.perf_counter() - t0) * 1e3
            if i >= warmup:
                ms.append(t)
    out.float().numpy().tofile(os.path.join(work, f"out_torch-{dtype_name}_{s}.f32"))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"ms": float(np.median(ms)), "runs_ms": [round(t, 3) for t in ms], "threads": threads,
                      "rss_mb": round(rss, 1), "torch": torch.__version__,
                      "attention": "sdpa" if sdpa is not None else "matmul+softmax"}))


# ---- the table ----------------------------------------------------------------------------------

def table(results_path, work):
    c = json.load(open(os.path.join(work, "config.json")))
    rows = [json.loads(line) for line in open(results_path) if line.strip()]
    order = []
    for r in rows:
        if r["runner"] not in order:
            order.append(r["runner"])
    seqs = sorted({r["S"] for r in rows})
    by = {(r["runner"], r["S"]): r for r in rows}
    total, linear = flops(c, 1)
    print("FLOPs per layer: 2*S*P_linear + 2*S^2*heads*head_dim (causal QK^T + PV), P_linear = "
          f"{linear // 2 / 1e6:.2f} M; GEMM-only runners (onednn-*, loopvla-gemms-*) count 2*S*P_linear only.")
    print("ms: median of the timed runs after warm-up; ratios: the runner's speed over the peer's (>1 = faster),"
          " same run.\n")
    head = f"{'S':>5} {'runner':<18} {'ms/layer':>10} {'GFLOP/s':>8} {'vs ORT f32':>10} {'vs torch bf16':>13} {'threads':>7} {'peak RSS MB':>11} {'1-cos vs lv-f32':>15} {'max|diff|':>10}"
    print(head)
    print("-" * len(head))
    for s in seqs:
        full, gemm = flops(c, s)
        ref_path = os.path.join(work, f"out_loopvla-f32_{s}.f32")
        ref = np.fromfile(ref_path, dtype=np.float32).astype(np.float64) if os.path.exists(ref_path) else None
        ort = by.get(("ort-f32", s), {}).get("ms")
        tbf = by.get(("torch-bf16", s), {}).get("ms")
        for name in order:
            r = by.get((name, s))
            if r is None:
                continue
            if "error" in r:
                print(f"{s:>5} {name:<18} {'failed: ' + r['error']}")
                continue
            ms = r["ms"]
            gemms_only = name.startswith("onednn") or "-gemms-" in name
            gflops = (gemm if gemms_only else full) / (ms * 1e6)
            vs_ort = f"{ort / ms:.2f}x" if ort else "-"
            vs_tbf = f"{tbf / ms:.2f}x" if tbf else "-"
            cos_s, diff_s = "-", "-"
            out_path = os.path.join(work, f"out_{name}_{s}.f32")
            if ref is not None and os.path.exists(out_path):
                y = np.fromfile(out_path, dtype=np.float32).astype(np.float64)
                if y.shape == ref.shape:
                    cos_s = f"{1 - np.dot(y, ref) / (np.linalg.norm(y) * np.linalg.norm(ref)):.1e}"
                    diff_s = f"{np.max(np.abs(y - ref)):.2e}"
            elif gemms_only:
                cos_s = diff_s = "(GEMMs)"
            rss = r.get("rss_mb")
            print(f"{s:>5} {name:<18} {ms:>10.2f} {gflops:>8.1f} {vs_ort:>10} {vs_tbf:>13} {r.get('threads', '-'):>7} "
                  f"{(f'{rss:.0f}' if rss else '-'):>11} {cos_s:>15} {diff_s:>10}")
        # Issue 13's targets, as speed ratios of this run (oneDNN: its GEMMs against our GEMMs, and
        # against our whole layer).
        targets = [("loopvla-f32", "ort-f32", 1.25), ("loopvla-bf16", "torch-bf16", 2.0),
                   ("loopvla-gemms-bf16", "onednn-bf16", 1.0), ("loopvla-bf16", "onednn-bf16", 1.0),
                   ("loopvla-int8", "loopvla-bf16", 1.3)]
        shown = []
        for ours, peer, want in targets:
            a, b = by.get((ours, s), {}).get("ms"), by.get((peer, s), {}).get("ms")
            if a and b:
                shown.append(f"{ours} vs {peer} {b / a:.2f}x (target >= {want}x)")
        if shown:
            print("      targets: " + "; ".join(shown))
        print()


def main(argv):
    cmd = argv[1] if len(argv) > 1 else ""
    if cmd == "prepare" and len(argv) >= 5:
        prepare(argv[2], argv[3], [int(s) for s in argv[4:]])
    elif cmd == "torch" and len(argv) == 9:
        run_torch(argv[2], argv[3], int(argv[4]), argv[5], int(argv[6]), int(argv[7]), int(argv[8]))
    elif cmd == "table" and len(argv) == 4:
        table(argv[2], argv[3])
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main(sys.argv)
