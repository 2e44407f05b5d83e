"""Runs `loopvla run` / `convert` on tiny synth Qwen3-VL checkpoints with images and compares with the
PyTorch float64 reference (vision_reference.py).

Error measure: max |loopvla - reference| / max |reference| per tensor. Tolerances: image_embeds and
deepstack_embeds 1e-4 (F32 checkpoint), 1e-3 (BF16 weights; both sides read the same BF16 values,
loopvla computes in f32); logits the same. Cases: a non-square image (grid 1x4x6), two images of
different shapes in either order, a text-only prompt on the same checkpoint, F32 and BF16, an untied
lm_head with one key/value head (MQA); the
identity conversion with images bit-identical to the source; named errors with no output file.
"""
import argparse
import os
import subprocess
import sys

import numpy as np
import torch

import safetensors_np
import vision_reference as ref

TOLERANCE = {"f32": 1e-4, "bf16": 1e-3}
GRID_A, GRID_B = (1, 4, 6), (1, 8, 4)  # in 4-pixel patches: 16x24 and 32x16 images


def max_rel(a, b):
    b = np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(np.asarray(a, dtype=np.float64) - b)) / np.max(np.abs(b)))


def make_untied_mqa(model, out, seed):
    """The synth checkpoint with one key/value head (MQA: the first head's k/v rows kept) and an untied
    lm_head of its own random values."""
    import json
    import shutil
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)
    with open(os.path.join(model, "config.json")) as f:
        config = json.load(f)
    text = config["text_config"]
    head_dim = text.get("head_dim", text["hidden_size"] // text["num_attention_heads"])
    text["num_key_value_heads"] = 1
    config["tie_word_embeddings"] = text["tie_word_embeddings"] = False
    tensors, _ = safetensors_np.read(os.path.join(model, "model.safetensors"))
    for name in list(tensors):
        if name.endswith(("self_attn.k_proj.weight", "self_attn.v_proj.weight", "self_attn.k_proj.bias", "self_attn.v_proj.bias")):
            tensors[name] = np.ascontiguousarray(tensors[name][:head_dim])
    embed = tensors["model.language_model.embed_tokens.weight"]
    tensors["lm_head.weight"] = np.random.default_rng(seed).standard_normal(embed.shape).astype(embed.dtype) * 0.05
    safetensors_np.write(os.path.join(out, "model.safetensors"), tensors)
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(config, f)


class Case:
    def __init__(self, loopvla, work, dtype, seed, variant=""):
        self.loopvla, self.work, self.dtype = loopvla, work, dtype
        self.model = os.path.join(work, f"tiny-vl-{dtype}" + (f"-seed{seed}" if variant else ""))
        subprocess.run([loopvla, "synth", "--preset", "tiny", "--arch", "qwen3-vl", "--dtype", dtype, "--seed", str(seed),
                        "-o", self.model], check=True, stdout=subprocess.DEVNULL)
        if variant == "untied-mqa":
            make_untied_mqa(self.model, self.model + "-untied-mqa", seed)
            self.model += "-untied-mqa"
        self.config, self.weights = ref.load(self.model)
        self.rng = np.random.default_rng(seed)
        vc = self.config["vision_config"]
        self.row = vc["in_channels"] * vc["temporal_patch_size"] * vc["patch_size"] ** 2
        self.merge = vc["spatial_merge_size"]

    def prompt(self, grids):
        """text, then per image: vision_start, image pads, a text token, text."""
        image, start = self.config["image_token_id"], self.config["vision_start_token_id"]
        text = lambda n: list(self.rng.integers(0, start - 1, n))
        ids = text(5)
        for t, h, w in grids:
            ids += [start] + [image] * (t * h * w // self.merge ** 2) + text(4)
        return np.array(ids, dtype=np.int64)

    def run(self, name, tensors, model=None, outputs=None, expect_error=None):
        inputs = os.path.join(self.work, f"{name}-in.safetensors")
        out = os.path.join(self.work, f"{name}-out.safetensors")
        if os.path.exists(out):
            os.remove(out)
        safetensors_np.write(inputs, tensors)
        command = [self.loopvla, "run", model or self.model, "--inputs", inputs, "-o", out] + (["--outputs", outputs] if outputs else [])
        done = subprocess.run(command, capture_output=True, text=True)
        if expect_error is not None:
            ok = done.returncode == 2 and expect_error in done.stderr and not os.path.exists(out)
            print(f"{'ok  ' if ok else 'FAIL'} {self.dtype:4s} {name}: exit {done.returncode}: {done.stderr.strip()}")
            return ok
        if done.returncode != 0:
            print(f"FAIL {name}: {done.stderr.strip()}")
            return None
        return safetensors_np.read(out)[0]

    def check_images(self, name, grids):
        ids = self.prompt(grids)
        pixels = self.rng.standard_normal((sum(t * h * w for t, h, w in grids), self.row))
        got = self.run(name, {"input_ids": ids, "pixel_values": pixels, "image_grid_thw": np.array(grids)})
        if got is None:
            return False
        pixels32 = pixels.astype(np.float32).astype(np.float64)  # what loopvla was given
        with torch.no_grad():
            embeds, deepstack = ref.vision_forward(self.config, self.weights, pixels32, grids)
            positions = ref.get_rope_index(self.config, ids, grids)
            _, logits = ref.text_forward(self.config, self.weights, ids, positions, embeds, deepstack)
        errors = {"image_embeds": max_rel(got["image_embeds"], embeds.numpy()),
                  "deepstack_embeds": max_rel(got["deepstack_embeds"], torch.stack(deepstack).numpy()),
                  "logits": max_rel(got["logits"], logits.numpy())}
        ok = all(e <= TOLERANCE[self.dtype] for e in errors.values())
        print(f"{'ok  ' if ok else 'FAIL'} {self.dtype:4s} {name:14s} " + "  ".join(f"{k} {v:.2e}" for k, v in errors.items()))
        return ok, got, {"input_ids": ids, "pixel_values": pixels, "image_grid_thw": np.array(grids)}

    def check_text_only(self):
        ids = self.prompt([])
        got = self.run("text-only", {"input_ids": ids})
        with torch.no_grad():
            _, logits = ref.text_forward(self.config, self.weights, ids, ref.get_rope_index(self.config, ids, []))
        error = max_rel(got["logits"], logits.numpy())
        ok = error <= TOLERANCE[self.dtype] and "image_embeds" not in got
        print(f"{'ok  ' if ok else 'FAIL'} {self.dtype:4s} text-only      logits {error:.2e}")
        return ok


def check_identity_conversion(case, source_out, inputs):
    """Anchors = the DeepStack layers, the rest one loop iteration, no heads: the same bits."""
    loop = os.path.join(case.work, "tiny-vl-identity.safetensors")
    if os.path.exists(loop):  # a previous run's: the refusal below must leave no file
        os.remove(loop)
    base = [case.loopvla, "convert", case.model, "-o", loop, "--no-heads", "--image-grid", "1x4x6,1x8x4"]
    layers = case.config["text_config"]["num_hidden_layers"]
    levels = len(case.config["vision_config"]["deepstack_visual_indexes"])
    refused = subprocess.run(base + ["--anchor-layers", str(levels - 1), "--loop-layers", str(layers - levels + 1), "--iterations", "1"],
                             capture_output=True, text=True)
    ok_refused = refused.returncode == 2 and "DeepStack" in refused.stderr and not os.path.exists(loop)
    print(f"{'ok  ' if ok_refused else 'FAIL'} convert refuses {levels - 1} anchors: {refused.stderr.strip()}")
    subprocess.run(base + ["--anchor-layers", str(levels), "--loop-layers", str(layers - levels), "--iterations", "1"],
                   check=True, stdout=subprocess.DEVNULL)
    got = case.run("identity", inputs, model=loop)
    same = {k: np.array_equal(got[k], source_out[k]) for k in ("hidden_states", "image_embeds", "deepstack_embeds")}
    ok = all(same.values())
    print(f"{'ok  ' if ok else 'FAIL'} identity conversion with images bit-identical: {same}")
    # verify with image inputs: the HF directory (its tower built for the inputs' grids) against the
    # identity conversion, every decoder layer and vision block compared at atol 0.
    verified = subprocess.run([case.loopvla, "verify", case.model, loop, "--inputs", os.path.join(case.work, "identity-in.safetensors"),
                               "--mark", "all", "--atol", "0", "--rtol", "0"], capture_output=True, text=True)
    ok_verify = verified.returncode == 0 and "vision.blocks.0" in verified.stdout and "PASSED" in verified.stdout
    print(f"{'ok  ' if ok_verify else 'FAIL'} verify --mark all with images, atol 0: {verified.stdout.strip().splitlines()[-1] if verified.stdout.strip() else verified.stderr.strip()}")
    ok = ok and ok_verify
    wrong_grid = dict(inputs, image_grid_thw=np.array([GRID_B, GRID_A]))
    ok_grid = case.run("identity-grid", wrong_grid, model=loop, expect_error="disagrees with the grids")
    return ok_refused and ok and ok_grid


def check_errors(case, inputs, loopvla, work):
    ids, pixels, grids = inputs["input_ids"], inputs["pixel_values"], inputs["image_grid_thw"]
    image = case.config["image_token_id"]
    one_less = np.delete(ids, np.nonzero(ids == image)[0][0])
    results = [
        case.run("err-pads", dict(inputs, input_ids=one_less), expect_error="placeholder tokens but its grid needs"),
        case.run("err-merge", dict(inputs, image_grid_thw=np.array([[1, 5, 6], [1, 8, 4]])), expect_error="multiples of the spatial merge size"),
        case.run("err-rows", dict(inputs, pixel_values=pixels[:-4]), expect_error="pixel_values has"),
    ]
    text_model = os.path.join(work, "tiny-qwen3")
    subprocess.run([loopvla, "synth", "--preset", "tiny", "--arch", "qwen3", "--dtype", "f32", "-o", text_model], check=True, stdout=subprocess.DEVNULL)
    results.append(case.run("err-no-tower", {"input_ids": ids % 200, "pixel_values": pixels, "image_grid_thw": grids}, model=text_model,
                            expect_error="without a vision tower"))
    return all(results)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--loopvla", required=True)
    parser.add_argument("--work", required=True)
    args = parser.parse_args()
    os.makedirs(args.work, exist_ok=True)
    results = []
    for seed, dtype in enumerate(("f32", "bf16"), start=1):
        case = Case(args.loopvla, args.work, dtype, seed)
        single = case.check_images("one-image", [GRID_A])
        pair = case.check_images("two-images-AB", [GRID_A, GRID_B])
        swapped = case.check_images("two-images-BA", [GRID_B, GRID_A])
        results += [single[0], pair[0], swapped[0], case.check_text_only()]
        if dtype == "f32":
            results.append(check_identity_conversion(case, pair[1], pair[2]))
            results.append(check_errors(case, pair[2], args.loopvla, args.work))
    # Untied lm_head and one key/value head (MQA), with two images.
    variant = Case(args.loopvla, args.work, "f32", 3, variant="untied-mqa")
    results.append(variant.check_images("untied-mqa-AB", [GRID_A, GRID_B])[0])
    print(f"{sum(results)} passed, {len(results) - sum(results)} failed")
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
