"""loopvla on StarVLA LoopOFT runs against the independent PyTorch reference (starvla_reference.py).

Tiny runs in the authors' exact format (make_starvla_run.py): A is L=2/N=12, a .pt BF16 state dict
with a stop threshold that runs many iterations; B is L=3/N=8, an F32 .safetensors one that halts
early. For each: `loopvla convert RUN --base-model BASE`, then `loopvla run POLICY --image primary
--image wrist --instruction TEXT`, with RUN and BASE moved away first (the policy file must be
self-contained), compared with the reference on the same frames and instruction:
  input_ids, iterations_run, selected_iteration equal; halting_s, halting_p, remaining within 1e-3;
  actions, normalized_actions within 1e-3 of max |a| (F32 weights) or 1e-2 (BF16 weights, f32 math
  in both); unnormalized_actions likewise (gripper exactly).
Also: the `last` selection variant (convert --selection last, reference --select last); the older
single loop token (--sufficiency-token-ids 140000 --sufficiency-tokens 1); an older checkpoint chosen
with --checkpoint; and bad runs (a missing config key, L*N != 24, statistics
without the embodiment, a missing / extra / mis-shaped checkpoint tensor, no --base-model), each an
exit code 2 with a message naming the problem and no output file.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import make_starvla_run  # noqa: E402
import safetensors_np  # noqa: E402
import starvla_reference  # noqa: E402

INSTRUCTION = "put both the alphabet soup and the tomato sauce in the basket"
RUNS = {  # name: make_starvla_run arguments, action tolerance (relative to max |a|)
    "A": (["--layers-per-block", "2", "--loops", "12", "--dtype", "bf16", "--format", "pt", "--stop-threshold", "0.001", "--seed", "1"], 1e-2),
    "B": (["--layers-per-block", "3", "--loops", "8", "--dtype", "f32", "--format", "safetensors", "--stop-threshold", "0.2", "--seed", "2"], 1e-3),
}
failures = []


def expect(ok, what):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        failures.append(what)


def loopvla_cli(loopvla, *args):
    return subprocess.run([loopvla, *args], capture_output=True, text=True)


def reference(run, base, images, out, *extra):
    starvla_reference.main(["--run", run, "--base", base, "--image", images[0], "--image", images[1], "--instruction", INSTRUCTION, "-o", out, *extra])
    return safetensors_np.read(out)[0]


def compare(name, got, want, action_tolerance):
    for key in ("input_ids", "iterations_run", "selected_iteration"):
        expect(np.array_equal(np.asarray(got[key]), np.asarray(want[key])), f"{name}: {key} equal ({np.asarray(want[key]).tolist() if key != 'input_ids' else len(want[key])})")
    for key in ("halting_s", "halting_p", "remaining"):
        g, w = np.asarray(got[key], np.float64), np.asarray(want[key], np.float64)
        err = np.abs(g - w).max() if g.shape == w.shape else np.inf
        expect(err <= 1e-3, f"{name}: {key} within 1e-3 (max error {err:.2e})")
    for key in ("actions", "normalized_actions", "unnormalized_actions"):
        g, w = np.asarray(got[key], np.float64), np.asarray(want[key], np.float64)
        err = np.abs(g - w).max() / max(np.abs(w).max(), 1e-12) if g.shape == w.shape else np.inf
        expect(err <= action_tolerance, f"{name}: {key} within {action_tolerance:g} of max |a| (relative error {err:.2e})")
    expect(np.array_equal(np.asarray(got["unnormalized_actions"])[:, -1], np.asarray(want["unnormalized_actions"])[:, -1]), f"{name}: gripper decisions equal")


def self_contained_run(loopvla, root, policy, images, out, *extra):
    """`loopvla run` with the run and base directories moved away: the policy file must carry everything."""
    hidden = [(os.path.join(root, d), os.path.join(root, d + ".away")) for d in ("run", "base")]
    for here, away in hidden:
        os.rename(here, away)
    try:
        done = loopvla_cli(loopvla, "run", policy, "--image", images[0], "--image", images[1], "--instruction", INSTRUCTION, "-o", out, *extra)
    finally:
        for here, away in hidden:
            os.rename(away, here)
    expect(done.returncode == 0, f"loopvla run {os.path.basename(policy)} without the run and base directories" + ("" if done.returncode == 0 else ": " + done.stderr.strip()))
    return safetensors_np.read(out)[0] if done.returncode == 0 else None


def expect_refused(loopvla, name, args, message, out):
    done = loopvla_cli(loopvla, *args)
    ok = done.returncode == 2 and message in done.stderr and not os.path.exists(out)
    expect(ok, f"refused: {name} (exit {done.returncode}, '{message}' in: {done.stderr.strip()[:160]})")


def bad_runs(loopvla, root, work):
    """Copies of run B, each broken in one way."""
    out = os.path.join(work, "bad.safetensors")
    base = os.path.join(root, "base")

    def broken_copy(label, edit):
        target = os.path.join(work, "bad-" + label)
        shutil.copytree(os.path.join(root, "run"), target)
        edit(target)
        return target

    def edit_yaml(key_path, value):
        def edit(run):
            import yaml
            path = os.path.join(run, "config.yaml")
            with open(path) as f:
                config = yaml.safe_load(f)
            node = config
            for key in key_path[:-1]:
                node = node[key]
            if value is None:
                del node[key_path[-1]]
            else:
                node[key_path[-1]] = value
            with open(path, "w") as f:
                yaml.safe_dump(config, f)
        return edit

    def edit_stats(run):
        path = os.path.join(run, "dataset_statistics.json")
        with open(path) as f:
            stats = json.load(f)
        stats = {"widowx": stats["franka"]}
        with open(path, "w") as f:
            json.dump(stats, f)

    def edit_checkpoint(change):
        def edit(run):
            path = os.path.join(run, "checkpoints", "steps_2000_model.safetensors")
            tensors, metadata = safetensors_np.read(path)
            change(tensors)
            os.remove(path)
            safetensors_np.write(path, tensors)
        return edit

    layer0 = "qwen_vl_interface.model.model.language_model.layers.0.mlp.down_proj.weight"
    fc1 = "action_model.model.fc1.weight"
    cases = [
        ("missing num_loop", edit_yaml(["framework", "qwenvl", "num_loop"], None), "framework.qwenvl.num_loop"),
        ("L*N != 24", edit_yaml(["framework", "qwenvl", "num_loop"], 7), "must be 24"),
        ("statistics without franka", edit_stats, "no statistics for embodiment 'franka'"),
        ("missing decoder tensor", edit_checkpoint(lambda t: t.pop(layer0)), "layers.0.mlp.down_proj.weight"),
        ("extra tensor", edit_checkpoint(lambda t: t.__setitem__("qwen_vl_interface.model.extra.weight", np.zeros(4, np.float32))), "unexpected tensor"),
        ("mis-shaped head", edit_checkpoint(lambda t: t.__setitem__(fc1, t[fc1][:, :-1].copy())), "heads.action.in_proj.weight"),
    ]
    for label, edit, message in cases:
        run = broken_copy(label.replace(" ", "-").replace("*", "x").replace("!", "n").replace("=", ""), edit)
        expect_refused(loopvla, label, ["convert", run, "--base-model", base, "-o", out], message, out)
    expect_refused(loopvla, "a placeholder id outside the vocabulary", ["convert", os.path.join(root, "run"), "--base-model", base, "--sufficiency-token-ids", "999999", "-o", out],
                   "outside the checkpoint's vocabulary", out)
    expect_refused(loopvla, "a run without --base-model", ["convert", os.path.join(root, "run"), "-o", out], "--base-model", out)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--loopvla", required=True)
    parser.add_argument("--work", default=None)
    args = parser.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="starvla-loopvla-")
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)

    for name, (make_args, tolerance) in RUNS.items():
        root = os.path.join(work, name)
        make_starvla_run.main([root, *make_args])
        run, base = os.path.join(root, "run"), os.path.join(root, "base")
        images = [os.path.join(root, "images", f) for f in ("primary.png", "wrist.png")]
        policy = os.path.join(root, "policy.safetensors")
        done = loopvla_cli(args.loopvla, "convert", run, "--base-model", base, "-o", policy)
        expect(done.returncode == 0, f"{name}: convert" + ("" if done.returncode == 0 else ": " + done.stderr.strip()))
        if done.returncode != 0:
            continue
        want = reference(run, base, images, os.path.join(root, "reference.safetensors"))
        got = self_contained_run(args.loopvla, root, policy, images, os.path.join(root, "loopvla.safetensors"))
        if got is not None:
            compare(name, got, want, tolerance)
        if name == "A":
            expect(int(want["iterations_run"]) >= 6, f"A: many iterations ({int(want['iterations_run'])})")
        if name == "B":
            expect(int(want["iterations_run"]) <= 3, f"B: halts early ({int(want['iterations_run'])})")
            last = os.path.join(root, "policy-last.safetensors")
            done = loopvla_cli(args.loopvla, "convert", run, "--base-model", base, "--selection", "last", "-o", last)
            expect(done.returncode == 0, "B: convert --selection last")
            want_last = reference(run, base, images, os.path.join(root, "reference-last.safetensors"), "--select", "last")
            got_last = self_contained_run(args.loopvla, root, last, images, os.path.join(root, "loopvla-last.safetensors"))
            if got_last is not None:
                compare("B last", got_last, want_last, tolerance)
            one = os.path.join(root, "policy-one-loop-token.safetensors")  # older LoopOFT: a single loop token
            done = loopvla_cli(args.loopvla, "convert", run, "--base-model", base, "--sufficiency-token-ids", "140000", "--sufficiency-tokens", "1", "-o", one)
            expect(done.returncode == 0, "B: convert with one loop token" + ("" if done.returncode == 0 else ": " + done.stderr.strip()))
            want_one = reference(run, base, images, os.path.join(root, "reference-one.safetensors"), "--loop-tokens", "1")
            got_one = self_contained_run(args.loopvla, root, one, images, os.path.join(root, "loopvla-one.safetensors"))
            if got_one is not None:
                compare("B one loop token", got_one, want_one, tolerance)
            decoy = os.path.join(run, "checkpoints", "steps_1000_model.safetensors")
            older = os.path.join(root, "policy-1000.safetensors")
            done = loopvla_cli(args.loopvla, "convert", run, "--base-model", base, "--checkpoint", decoy, "-o", older)
            expect(done.returncode == 0, "B: convert --checkpoint steps_1000")
            want_older = reference(run, base, images, os.path.join(root, "reference-1000.safetensors"), "--checkpoint", decoy)
            got_older = self_contained_run(args.loopvla, root, older, images, os.path.join(root, "loopvla-1000.safetensors"))
            if got_older is not None:
                compare("B steps_1000", got_older, want_older, tolerance)
                expect(not np.array_equal(got_older["actions"][0], got["actions"][0]), "B: the older checkpoint gives other actions")
            bad_runs(args.loopvla, root, work)

    if failures:
        print(f"check_starvla_loopvla: {len(failures)} failure(s)")
        sys.exit(1)
    print("check_starvla_loopvla: all checks passed")


if __name__ == "__main__":
    main()
