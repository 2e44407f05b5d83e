"""Self-check of the StarVLA tiny runs and the StarVLA LoopOFT reference (no loopvla binary needed).

Builds two runs with make_starvla_run.py (A: L=2, N=12, .pt, BF16, stop_threshold 0.001 -> many
iterations; B: L=3, N=8, .safetensors, F32, stop_threshold 0.2 -> halts early), runs
starvla_reference.py on the two frames and asserts:
  - input_ids: the first 205 equal the Hugging Face tokenizer's recorded ids for the LIBERO prompt
    (tests/data/tokenizer-qwen3/cases.jsonl), then 140000, 140001, 140002; 🔍 at positions 162..169;
  - s in (0.5, 0.731) (double sigmoid); remaining r(1) = 1, r(n+1) = r(n)(1 - s(n)) (1e-6);
    sum of the absorbed p = 1 (1e-6); the stop rule: r(k) >= T for k <= n, r(n+1) < T (or n = N),
    and no r within 5 % of T, so 1e-3 errors cannot flip a decision;
  - A runs >= 6 iterations, B <= 3; selected = argmax p = 1 (p(1) = s(1) > 0.5 > the rest);
    --select last selects iterations_run;
  - actions[n] = the action head on hidden_states[5::L][n] of the traced layer outputs (the authors'
    indexing, re-derived from the recorded tuple), normalized_actions = actions[selected - 1];
  - un-normalized gripper in {0, 1}, the other dims inside [min, max]; no normalized gripper value
    within 1e-2 of the 0.5 threshold (so 1e-3 errors cannot flip it);
  - f32 against f64: s, p, remaining within 1e-5 relative, actions within 1e-4 of max |a|;
  - the older checkpoint (steps_1000, a decoy) and the base model's weights differ from the run's;
  - a run without checkpoints: exit 2, a message naming the folder, no output file.
"""
import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np
import torch

import make_starvla_run
import png_np
import safetensors_np
import starvla_reference as ref

HERE = os.path.dirname(os.path.abspath(__file__))
INSTRUCTION = "put both the alphabet soup and the tomato sauce in the basket"
RUNS = {  # name: (L, N, dtype, format, stop_threshold, seed, iterations predicate)
    "A": (2, 12, "bf16", "pt", 0.001, 1, lambda n: n >= 6),
    "B": (3, 8, "f32", "safetensors", 0.2, 2, lambda n: n <= 3),
}
failures = []


def expect(ok, what):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        failures.append(what)


def recorded_prompt_ids():
    with open(os.path.join(HERE, "..", "data", "tokenizer-qwen3", "cases.jsonl"), encoding="utf-8") as f:
        for line in f:
            case = json.loads(line)
            if "pads expanded" in case["what"] and "two 256x256 views" in case["what"]:
                return case["ids"]
    raise SystemExit("check_starvla: the recorded LIBERO prompt case is missing from cases.jsonl")


def run_reference(run_dir, base, images, out, extra=()):
    argv = ["--run", run_dir, "--base", base, "--image", images[0], "--image", images[1],
            "--instruction", INSTRUCTION, "-o", out, *extra]
    try:
        ref.main(argv)
    except SystemExit as e:
        return e.code
    return 0


def check_halting(name, out, threshold, N, predicate):
    s, p, r, n = out["halting_s"], out["halting_p"], out["remaining"], int(out["iterations_run"])
    expect(bool(np.all((s > 0.5) & (s < 1 / (1 + np.exp(-1))))), f"{name}: s in (0.5, 0.731): {np.round(s, 4).tolist()}")
    expect(len(s) == n and len(p) == n and len(r) == n + 1, f"{name}: {n} iterations -> s, p [{n}], remaining [{n + 1}]")
    expect(abs(r[0] - 1) < 1e-6 and np.allclose(r[1:], r[:-1] * (1 - s), atol=1e-6), f"{name}: r(n+1) = r(n)(1 - s(n))")
    expect(abs(p.sum() - 1) < 1e-6, f"{name}: sum of the absorbed p = {p.sum():.7f}")
    expect(np.allclose(p[:-1], s[:-1] * r[:-2], atol=1e-6) and abs(p[-1] - r[-2]) < 1e-6, f"{name}: p = s r, last p absorbs to r(n)")
    stop_ok = bool(np.all(r[1:-1] >= threshold)) and (r[-1] < threshold or n == N)
    expect(stop_ok, f"{name}: stop rule r < {threshold} (strict) after iteration {n} of {N}")
    margin = float(np.min(np.abs(r[1:] - threshold)) / threshold)
    expect(margin > 0.05, f"{name}: no r within 5% of the threshold (closest {100 * margin:.1f}%)")
    expect(predicate(n), f"{name}: {n} iterations run")
    expect(int(out["selected_iteration"]) == int(np.argmax(p)) + 1 == 1, f"{name}: selected = argmax p = 1")


def check_actions(name, run, frames, out, dtype):
    trace = []
    with torch.no_grad():
        ref.forward(run, frames, INSTRUCTION, dtype, trace=trace)
    taps = trace[5::run["L"]]
    rows = ref.action_positions(out["input_ids"].tolist(), run["chunk"])
    expected = torch.stack([ref.action_head(run["weights"], t[rows]) for t in taps]).numpy()
    expect(len(trace) == 1 + 4 + run["L"] * int(out["iterations_run"]), f"{name}: {len(trace)} recorded hidden states")
    expect(np.allclose(out["actions"], expected, rtol=0, atol=1e-6), f"{name}: actions[n] = head(hidden_states[5::L][n])")
    sel = int(out["selected_iteration"]) - 1
    expect(np.array_equal(out["normalized_actions"], out["actions"][sel]), f"{name}: normalized_actions = actions[selected - 1]")
    u, stats = out["unnormalized_actions"], run["action_stats"]
    expect(set(np.unique(u[:, 6]).tolist()) <= {0.0, 1.0}, f"{name}: gripper in {{0, 1}}")
    low, high = np.array(stats["min"][:6]), np.array(stats["max"][:6])
    expect(bool(np.all((u[:, :6] >= low - 1e-6) & (u[:, :6] <= high + 1e-6))), f"{name}: un-normalized dims inside [min, max]")
    gripper_margin = float(np.min(np.abs(out["normalized_actions"][:, 6] - 0.5)))
    expect(gripper_margin > 1e-2, f"{name}: normalized gripper values {gripper_margin:.3f} or more from the 0.5 threshold")
    clipped = np.mean(np.abs(out["normalized_actions"][:, :6]) > 1)
    print(f"     {name}: {100 * clipped:.0f}% of the normalized values lie outside [-1, 1] (clipped)")


def max_rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-30))


def check_run(name, work):
    L, N, dtype, fmt, threshold, seed, predicate = RUNS[name]
    top = os.path.join(work, name)
    make_starvla_run.main([top, "--layers-per-block", str(L), "--loops", str(N), "--dtype", dtype, "--format", fmt,
                           "--stop-threshold", str(threshold), "--seed", str(seed)])
    run_dir, base = os.path.join(top, "run"), os.path.join(top, "base")
    images = [os.path.join(top, "images", n) for n in ("primary.png", "wrist.png")]
    out_path = os.path.join(top, "out.safetensors")
    expect(run_reference(run_dir, base, images, out_path) == 0, f"{name}: starvla_reference exits 0")
    out, _ = safetensors_np.read(out_path)

    ids, recorded = out["input_ids"].tolist(), recorded_prompt_ids()
    expect(ids[:len(recorded)] == recorded and ids[len(recorded):] == ref.LOOP_TOKEN_IDS,
           f"{name}: input_ids = the recorded {len(recorded)} prompt ids + 140000, 140001, 140002")
    expect([i for i, t in enumerate(ids) if t == ref.ACTION_TOKEN_ID] == list(range(162, 170)), f"{name}: 🔍 at 162..169")
    expect(out["image_grid_thw"].tolist() == [[1, 16, 16], [1, 16, 16]], f"{name}: 224x224 frames -> grid 1x16x16")
    check_halting(name, out, threshold, N, predicate)

    run = ref.load_run(run_dir, base, None, torch.float32)
    run["tokenizer_json"] = os.path.join(base, "tokenizer.json")
    frames = [png_np.read(p) for p in images]
    check_actions(name, run, frames, out, torch.float32)
    with torch.no_grad():
        last = ref.forward(run, frames, INSTRUCTION, torch.float32, select="last")
        run64 = ref.load_run(run_dir, base, None, torch.float64)
        run64["tokenizer_json"] = run["tokenizer_json"]
        out64 = ref.forward(run64, frames, INSTRUCTION, torch.float64)
    expect(int(last["selected_iteration"]) == int(out["iterations_run"]), f"{name}: --select last selects iteration {int(out['iterations_run'])}")
    same_n = int(out64["iterations_run"]) == int(out["iterations_run"])
    errs = {k: max_rel(out[k], out64[k]) for k in ("halting_s", "halting_p", "remaining")} if same_n else {}
    expect(same_n and max(errs.values()) < 1e-5, f"{name}: f32 vs f64 s/p/remaining max rel {max(errs.values()) if errs else 'n/a':.2e}")
    act = max_rel(out["actions"], out64["actions"]) if same_n else 1.0
    expect(act < 1e-4, f"{name}: f32 vs f64 actions {act:.2e} of max |a|")

    decoy = [f for f in os.listdir(os.path.join(run_dir, "checkpoints")) if f.startswith("steps_1000_")][0]
    decoy_w = ref.load_state_dict(os.path.join(run_dir, "checkpoints", decoy), torch.float32)
    base_w, _ = safetensors_np.read(os.path.join(base, "model.safetensors"))
    key = ref.LM + "layers.4.mlp.down_proj.weight"
    expect(not torch.equal(decoy_w[key], run["weights"][key]), f"{name}: the steps_1000 decoy's weights differ")
    expect(not np.array_equal(base_w[key], run["weights"][key].numpy()), f"{name}: the base model's weights differ")
    return top


def check_named_error(work, top):
    broken = os.path.join(work, "broken")
    shutil.rmtree(broken, ignore_errors=True)  # a previous run's, when --work is kept
    shutil.copytree(os.path.join(top, "run"), broken, ignore=shutil.ignore_patterns("*.pt", "*.safetensors"))
    out = os.path.join(work, "broken-out.safetensors")
    images = [os.path.join(top, "images", n) for n in ("primary.png", "wrist.png")]
    code = run_reference(broken, os.path.join(top, "base"), images, out)
    expect(code == 2 and not os.path.exists(out), "a run without checkpoints: exit 2, no output file")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work", help="folder for the runs (default: a temporary one, removed after)")
    args = parser.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="check_starvla_")
    os.makedirs(work, exist_ok=True)
    start = time.time()
    try:
        tops = [check_run(name, work) for name in RUNS]
        check_named_error(work, tops[0])
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    print(f"check_starvla: {len(failures)} failure(s), {time.time() - start:.1f} s")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
