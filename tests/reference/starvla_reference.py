"""PyTorch reference of StarVLA LoopOFT inference (the authors' released code, not the paper), written
from their files (boyangshen/starVLA: VLM4A/LoopOFT.py predict_action, LoopVLM.build_qwenvl_inputs,
qwen3_vl/modeling_qwen3_vl.py Qwen3VLTextModel.forward @19a17c43, MLP_ActionHeader.py, the LIBERO
client's unnormalize_actions) and /work/shared/reference/starvla-loopoft.md; independent of loopvla's C++.

    prompt  = chat template, images first: <|im_start|>user\\n (<|vision_start|><|image_pad|>*n<|vision_end|>)*2
              CoT_prompt.replace("{instruction}", lang + " Please predict the next 8 robot actions: <action>🔍*8<action>.")
              <|im_end|>\\n<|im_start|>assistant\\n, then the loop tokens 140000, 140001, 140002
    h       = embed_tokens[ids], image-pad rows <- the fine-tuned ViT's merged features; DeepStack level j
              added at those rows after decoder layer j (j < 3); plain causal mask; M-RoPE (get_rope_index)
    anchors = layers 0..3;  iteration n = 1..N: layers 4..3+L in order (the same weights every time)
              tap(n) = output of block layer 4 (the FIRST block layer) = hidden_states[5 + L(n-1)], pre-norm
              s(n)   = sigmoid(halting_projector(h[-1]))   (the projector ends in a Sigmoid: s in (0.5, 0.731))
              p(n) = s r, r <- r (1 - s); stop when r < stop_threshold (strict)
    after   : p(last) += r;  n* = argmax p (ties: first) or the last iteration (--select last)
    action  = MLPResNet(tap(n*) at the last 8 occurrences of 146663)  -> normalized [8, 7]
    client  : clip [-1, 1]; gripper (dim 6) < 0.5 -> 0 else 1; masked dims 0.5 (a + 1)(max - min) + min

Every weight comes from the run's checkpoint (highest step unless --checkpoint); the base directory
supplies config.json, preprocessor_config.json and tokenizer.json only. BF16 weights are upcast
(exactly) and the math runs in --precision f32 (default) or f64.

Usage:
    python3 starvla_reference.py --run RUN_DIR --base BASE_DIR --image A.png --image B.png --instruction TEXT
                                 -o OUT.safetensors [--checkpoint FILE] [--precision f32|f64]
                                 [--loop-tokens 3] [--select argmax|last] [--resize native|float]
"""
import argparse
import json
import os
import re
import sys

import numpy as np
import torch
import torch.nn.functional as F
import yaml

import png_np
import preprocess_reference
import qwen_tokenizer_reference
import safetensors_np
import vision_reference as vr

ANCHORS = 4
ACTION_TOKEN_ID = 146663  # "🔍"
ACTION_TOKEN = "\U0001F50D"
LOOP_TOKEN_IDS = [140000, 140001, 140002]
RUN_PREFIX = "qwen_vl_interface.model."  # the LoopOFT module's path to Qwen3VLForConditionalGeneration
LM = "model.language_model."
HEAD_EPS = 1e-5  # nn.LayerNorm's default, in the halting projector and the action head


class RunError(Exception):
    pass


# ---- the run directory --------------------------------------------------------------------------

def latest_checkpoint(run_dir):
    folder = os.path.join(run_dir, "checkpoints")
    found = []
    for name in os.listdir(folder) if os.path.isdir(folder) else []:
        m = re.fullmatch(r"steps_(\d+)_(pytorch_model\.pt|model\.safetensors)", name)
        if m:
            found.append((int(m.group(1)), os.path.join(folder, name)))
    if not found:
        raise RunError(f"{folder}: no steps_<N>_pytorch_model.pt or steps_<N>_model.safetensors")
    return max(found)[1]


def load_state_dict(path, dtype):
    """The checkpoint's tensors renamed to HF names (model.visual.*, model.language_model.*, lm_head.weight)
    and action_model.* kept, converted to dtype."""
    if path.endswith(".pt"):
        raw = torch.load(path, map_location="cpu", weights_only=True)
        tensors = {k: v.to(dtype) for k, v in raw.items()}
    elif path.endswith(".safetensors"):
        tensors = {k: torch.tensor(v, dtype=dtype) for k, v in safetensors_np.read(path)[0].items()}
    else:
        raise RunError(f"{path}: a checkpoint ends in .pt or .safetensors")
    out = {}
    for k, v in tensors.items():
        if k.startswith(RUN_PREFIX):
            out[k[len(RUN_PREFIX):]] = v
        elif k.startswith("action_model."):
            out[k] = v
        else:
            raise RunError(f"{path}: unexpected tensor {k}")
    return out


def field(tree, dotted, label):
    """tree["a"]["b"]... for dotted "a.b", or a RunError naming the file and the missing key."""
    for key in dotted.split("."):
        if not isinstance(tree, dict) or key not in tree:
            raise RunError(f"{label}: no {dotted}")
        tree = tree[key]
    return tree


def load_run(run_dir, base_dir, checkpoint, dtype):
    with open(os.path.join(run_dir, "config.yaml"), encoding="utf-8") as f:
        cfg = yaml.safe_load(f)
    with open(os.path.join(run_dir, "dataset_statistics.json"), encoding="utf-8") as f:
        stats = json.load(f)
    with open(os.path.join(base_dir, "config.json"), encoding="utf-8") as f:
        hf = json.load(f)
    with open(os.path.join(base_dir, "preprocessor_config.json"), encoding="utf-8") as f:
        pre = json.load(f)
    yaml_label = os.path.join(run_dir, "config.yaml")
    get = lambda dotted: field(cfg, dotted, yaml_label)
    if get("datasets.vla_data").get("image_size"):
        # predict_action would resize_images() the frames first; this reference does not model that step.
        raise RunError(f"{yaml_label}: datasets.vla_data.image_size is set; only runs without it are supported")
    path = checkpoint or latest_checkpoint(run_dir)
    return {
        "L": int(get("framework.qwenvl.num_preserved_layers")), "N": int(get("framework.qwenvl.num_loop")),
        "stop_threshold": float(get("framework.qwenvl.stop_threshold")),
        "cot_prompt": get("datasets.vla_data").get("CoT_prompt"),
        "chunk": int(get("framework.action_model.past_action_window_size")) + 1
                 + int(get("framework.action_model.future_action_window_size")),
        "action_stats": field(stats, "franka.action", os.path.join(run_dir, "dataset_statistics.json")),
        "hf": hf, "preprocessor": pre, "checkpoint": path, "weights": load_state_dict(path, dtype),
    }


# ---- prompt ------------------------------------------------------------------------------------

def prompt_text(instruction, cot_prompt, pads_per_image, chunk):
    suffix = f" Please predict the next {chunk} robot actions: <action>{ACTION_TOKEN * chunk}<action>."
    text = instruction + suffix
    if cot_prompt:
        text = cot_prompt.replace("{instruction}", text)
    vision = "".join("<|vision_start|>" + "<|image_pad|>" * n + "<|vision_end|>" for n in pads_per_image)
    return "<|im_start|>user\n" + vision + text + "<|im_end|>\n<|im_start|>assistant\n"


# ---- heads -------------------------------------------------------------------------------------

def halting_score(w, x):
    """halting_projector (Linear, LayerNorm, ReLU, Linear, Sigmoid), then the forward's own sigmoid."""
    p = LM + "halting_projector."
    y = F.linear(x, w[p + "0.weight"], w[p + "0.bias"])
    y = F.relu(F.layer_norm(y, y.shape[-1:], w[p + "1.weight"], w[p + "1.bias"], HEAD_EPS))
    return torch.sigmoid(torch.sigmoid(F.linear(y, w[p + "3.weight"], w[p + "3.bias"])))


def action_head(w, x):
    """L1RegressionActionHead.predict_action: MLPResNet per action token, [8, H] -> [8, 7]."""
    p = "action_model.model."
    ln = lambda v, n: F.layer_norm(v, v.shape[-1:], w[p + n + ".weight"], w[p + n + ".bias"], HEAD_EPS)
    lin = lambda v, n: F.linear(v, w[p + n + ".weight"], w[p + n + ".bias"])
    x = F.relu(lin(ln(x, "layer_norm1"), "fc1"))
    for b in range(2):
        q = f"mlp_resnet_blocks.{b}.ffn."
        x = x + F.relu(lin(ln(x, q + "0"), q + "1"))
    return lin(ln(x, "layer_norm2"), "fc2")


def action_positions(ids, chunk):
    """_gather_action_token_embeddings: the last `chunk` occurrences of 🔍, in order."""
    where = [i for i, t in enumerate(ids) if t == ACTION_TOKEN_ID]
    if len(where) < chunk:
        raise RunError(f"the prompt holds {len(where)} action tokens {ACTION_TOKEN_ID}, fewer than {chunk}")
    return torch.tensor(where[-chunk:])


def unnormalize(actions, stats):
    """model2libero_interface.ModelClient.unnormalize_actions."""
    a = np.clip(np.array(actions, dtype=np.float64), -1, 1)
    a[:, 6] = np.where(a[:, 6] < 0.5, 0, 1)
    high, low = np.array(stats["max"]), np.array(stats["min"])
    mask = np.array(stats.get("mask", [True] * len(low)), dtype=bool)
    return np.where(mask, 0.5 * (a + 1) * (high - low) + low, a)


# ---- the forward -------------------------------------------------------------------------------

def forward(run, frames, instruction, dtype, loop_tokens=3, select="argmax", resize="native", trace=None):
    """trace: a list that receives every decoder-layer output in call order, after the input embeddings
    (what the authors' check_model_inputs hook records as hidden_states), for cross-checks."""
    w, hf = run["weights"], run["hf"]
    record = trace.append if trace is not None else (lambda x: None)
    tc, L, N = hf["text_config"], run["L"], run["N"]
    for i in range(ANCHORS + L):
        if f"{LM}layers.{i}.input_layernorm.weight" not in w:
            raise RunError(f"{run['checkpoint']}: decoder layer {i} is missing (config.yaml says L = {L})")
    params = preprocess_reference.processor_params(run["preprocessor"])
    resize_fn = preprocess_reference.resize_uint8_native if resize == "native" else preprocess_reference.resize_uint8
    pixel_values, grid_thw, _ = preprocess_reference.preprocess(frames, params, resize=resize_fn)
    merge = hf["vision_config"]["spatial_merge_size"]
    pads = [int(t * h * ww // merge ** 2) for t, h, ww in grid_thw]
    tokenizer = qwen_tokenizer_reference.QwenTokenizer(run["tokenizer_json"])
    ids = tokenizer.encode(prompt_text(instruction, run["cot_prompt"], pads, run["chunk"])) + LOOP_TOKEN_IDS[:loop_tokens]

    image_embeds, deepstack = vr.vision_forward(hf, w, pixel_values, grid_thw.tolist())
    position_ids = vr.get_rope_index(hf, ids, grid_thw.tolist())
    cos, sin = vr.text_rope(tc, position_ids, dtype)
    ids_t = torch.tensor(ids)
    rows = torch.nonzero(ids_t == hf["image_token_id"])[:, 0]
    h = w[LM + "embed_tokens.weight"][ids_t].clone()
    h[rows] = image_embeds
    record(h)
    causal = torch.full((len(ids), len(ids)), float("-inf"), dtype=dtype).triu(1)
    layer = lambda i, x: vr.decoder_layer(tc, w, f"{LM}layers.{i}.", x, cos, sin, causal)
    for i in range(ANCHORS):
        h = layer(i, h)
        record(h)
        if i < min(3, len(deepstack)):  # in place, as _deepstack_process: the recorded entry changes too
            h[rows] = h[rows] + deepstack[i]

    act_rows = action_positions(ids, run["chunk"])
    r = torch.ones((), dtype=dtype)
    s_list, p_list, r_list, actions = [], [], [r.clone()], []
    for n in range(N):
        for j in range(L):
            h = layer(ANCHORS + j, h)
            record(h)
            if j == 0:  # hidden_states[:, 5::L]: the first block layer's output, pre-norm
                actions.append(action_head(w, h[act_rows]))
        s = halting_score(w, h[-1])[0]
        s_list.append(s)
        p_list.append(s * r)
        r = r * (1 - s)
        r_list.append(r.clone())
        if bool(r < run["stop_threshold"]):
            break
    absorbed = torch.stack(p_list).clone()
    absorbed[-1] = absorbed[-1] + r
    chosen = int(torch.argmax(absorbed)) if select == "argmax" else len(p_list) - 1
    normalized = actions[chosen].detach().numpy()
    return {
        "input_ids": np.array(ids, dtype=np.int64), "position_ids": position_ids.numpy(),
        "pixel_values": pixel_values, "image_grid_thw": grid_thw,
        "halting_s": torch.stack(s_list).numpy(), "halting_p": absorbed.numpy(),
        "remaining": torch.stack(r_list).numpy(),
        "iterations_run": np.array(len(p_list), dtype=np.int64),
        "selected_iteration": np.array(chosen + 1, dtype=np.int64),
        "actions": torch.stack(actions).detach().numpy(),
        "normalized_actions": normalized,
        "unnormalized_actions": unnormalize(normalized, run["action_stats"]),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, help="StarVLA run directory (config.yaml, dataset_statistics.json, checkpoints/)")
    parser.add_argument("--base", required=True, help="the HF Qwen3-VL directory the run was trained from")
    parser.add_argument("--image", action="append", required=True, help="PNG frame; primary first, then wrist")
    parser.add_argument("--instruction", required=True)
    parser.add_argument("-o", "--output", required=True)
    parser.add_argument("--checkpoint", help="a checkpoint file (default: the highest step in RUN_DIR/checkpoints)")
    parser.add_argument("--precision", choices=("f32", "f64"), default="f32")
    parser.add_argument("--loop-tokens", type=int, choices=(1, 2, 3), default=3,
                        help="loop tokens appended (3: VLM4A LoopOFT, 1: older LoopOFT)")
    parser.add_argument("--select", choices=("argmax", "last"), default="argmax",
                        help="argmax of the absorbed p (VLM4A, newest) or the last iteration (older)")
    parser.add_argument("--resize", choices=("native", "float"), default="native",
                        help="torchvision's uint8 CPU bicubic (native) or its float path")
    args = parser.parse_args(argv)
    dtype = torch.float32 if args.precision == "f32" else torch.float64
    try:
        run = load_run(args.run, args.base, args.checkpoint, dtype)
        run["tokenizer_json"] = os.path.join(args.base, "tokenizer.json")
        frames = [png_np.read(path) for path in args.image]
        with torch.no_grad():
            out = forward(run, frames, args.instruction, dtype, args.loop_tokens, args.select, args.resize)
    except (RunError, KeyError, OSError, ValueError) as e:
        print(f"starvla_reference: {e}", file=sys.stderr)
        sys.exit(2)
    tmp = args.output + ".tmp"
    safetensors_np.write(tmp, out)
    os.replace(tmp, args.output)
    print(f"starvla_reference: {len(out['input_ids'])} tokens, {int(out['iterations_run'])} iterations, "
          f"selected {int(out['selected_iteration'])}, s = {np.round(out['halting_s'], 4).tolist()}")


if __name__ == "__main__":
    main()
