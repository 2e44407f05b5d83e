#!/usr/bin/env bash
# The main job on the bundled example model, end to end: installs what is missing, builds loopvla,
# then import (synthesize + inspect) -> convert -> optimize -> codegen -> build -> run -> verify,
# and runs the generated runtime in the example control loop. Prints a short summary at the end.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
BUILD_DIR="$root/build-demo" bash "$root/scripts/build.sh" -DLOOPVLA_TESTS=OFF -DLOOPVLA_BENCH=OFF
loopvla="$root/build-demo/cli/loopvla"
work="$root/build-demo/demo"
rm -rf "$work" && mkdir -p "$work"

echo "== 1. import: synthesize the example model (Qwen3-VL decoder layout, tiny shapes, 4 layers; seeded, so every machine gets the same bytes) and inspect it, reading every value"
"$loopvla" synth --preset tiny --arch qwen3-vl --dtype bf16 --seed 7 -o "$work/example-hf"
"$loopvla" inspect "$work/example-hf" --check-values

echo "== 2. convert: 1 anchor layer + 2 shared layers x 4 iterations, OFT action head, cross-attention sufficiency head"
"$loopvla" convert "$work/example-hf" -o "$work/example-loop.safetensors" \
  --anchor-layers 1 --loop-layers 2 --iterations 4 --action-tokens 8 --chunk 8 --action-dim 7 \
  --sufficiency-tokens 3 --sufficiency-head cross_attention --seed 7
"$loopvla" inspect "$work/example-loop.safetensors" --seq-len 64 | head -6

echo "== 3. optimize: fusion, constant folding, CSE, DCE, memory plan"
"$loopvla" optimize "$work/example-loop.safetensors" -o "$work/example-opt.safetensors"

echo "== 4. codegen + build: specialized C++ runtime, packed weights, libpolicy.a and the policy program"
"$loopvla" build "$work/example-opt.safetensors" -o "$work/example-runtime"

echo "== 5. verify: the optimized model against the loop model, then the generated binary against the interpreter at atol 0, per recipe"
"$loopvla" verify "$work/example-loop.safetensors" "$work/example-opt.safetensors" --random-inputs --seed 3 --atol 1e-6 --rtol 1e-6 | tail -1
verified=0
for recipe in fixed:1 fixed:4 optimal adaptive:0.68 adaptive:0.95; do
  "$loopvla" verify "$work/example-opt.safetensors" "$work/example-runtime" --random-inputs --seed 2 --seq-len 40 --recipe "$recipe" \
    --atol 0 --rtol 0 --save-inputs "$work/step-inputs.safetensors" > "$work/verify-$recipe.txt"
  echo "   $recipe: $(tail -1 "$work/verify-$recipe.txt")"
  verified=$((verified + 1))
done

echo "== 6. run: one control step per recipe on the interpreter, then the generated binary with its halting trace"
for recipe in fixed:2 optimal adaptive:0.68 adaptive:0.95; do
  echo "-- recipe $recipe"
  "$loopvla" run "$work/example-opt.safetensors" --inputs "$work/step-inputs.safetensors" --recipe "$recipe" -o "$work/step-$recipe.safetensors"
done
"$work/example-runtime/build/policy" --inputs "$work/step-inputs.safetensors" -o "$work/policy-step.safetensors" --trace

echo "== 7. the generated runtime in a fixed-rate control loop (examples/control_loop)"
cmake -S "$root/examples/control_loop" -B "$work/control-loop-build" -DPOLICY_DIR="$work/example-runtime" > "$work/control-loop-build.log" 2>&1
cmake --build "$work/control-loop-build" -j >> "$work/control-loop-build.log" 2>&1
"$work/control-loop-build/control_loop" "$work/example-runtime/weights.bin" "$root/examples/control_loop/observations.txt" --hz 10

echo "== 8. frames in, actions out: a tiny StarVLA LoopOFT run in the authors' format (tests/reference/make_starvla_run.py) -> convert -> two camera frames + an instruction -> an action chunk"
/usr/bin/python3 "$root/tests/reference/make_starvla_run.py" "$work/starvla" --layers-per-block 3 --loops 8 --dtype bf16 --format pt --stop-threshold 0.2 --seed 2
"$loopvla" convert "$work/starvla/run" --base-model "$work/starvla/base" -o "$work/starvla-policy.safetensors"
"$loopvla" inspect "$work/starvla-policy.safetensors" | grep -E "profile|prompt|frames|actions" | cut -c1-160
"$loopvla" run "$work/starvla-policy.safetensors" --image "$work/starvla/images/primary.png" --image "$work/starvla/images/wrist.png" \
  --instruction "put both the alphabet soup and the tomato sauce in the basket" -o "$work/starvla-step.safetensors"
/usr/bin/python3 - "$work/starvla-step.safetensors" "$root/tests/reference" <<'PY'
import sys
sys.path.insert(0, sys.argv[2])
import numpy as np, safetensors_np
out = safetensors_np.read(sys.argv[1])[0]
np.set_printoptions(precision=3, suppress=True)
print(f"   {len(out['input_ids'])} prompt tokens; action chunk (un-normalized, 8 steps x 7 DoF: xyz, rotation, gripper):")
print(out["unnormalized_actions"])
PY

binary=$(stat -c %s "$work/example-runtime/build/policy")
echo "== summary"
echo "   model: $(du -sh "$work/example-hf" | cut -f1) HF checkpoint -> $(du -h "$work/example-loop.safetensors" | cut -f1) loop form -> $(du -h "$work/example-opt.safetensors" | cut -f1) optimized -> $(du -h "$work/example-runtime/weights.bin" | cut -f1) packed weights"
echo "   runtime: $work/example-runtime (policy binary $binary bytes, libpolicy.a, policy.h)"
echo "   generated binary vs interpreter: bit-identical under $verified recipes (verify --atol 0)"
