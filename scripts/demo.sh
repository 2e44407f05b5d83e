#!/usr/bin/env bash
# The main job on the bundled example model: installs what is missing, builds loopvla, synthesizes
# the example checkpoint (seeded: every machine gets the same bytes), inspects it, converts it to a
# LoopVLA loop model and runs one control step under each halting recipe.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
BUILD_DIR="$root/build-demo" bash "$root/scripts/build.sh" -DLOOPVLA_TESTS=OFF -DLOOPVLA_BENCH=OFF
loopvla="$root/build-demo/cli/loopvla"
work="$root/build-demo/demo"
mkdir -p "$work"

echo "== 1. synthesize the example model (Qwen3-VL decoder layout, tiny shapes, 4 layers)"
"$loopvla" synth --preset tiny --arch qwen3-vl --dtype bf16 --seed 7 -o "$work/example-hf"
echo "== 2. inspect it, reading every value"
"$loopvla" inspect "$work/example-hf" --check-values

echo "== 3. convert: 1 anchor layer + 2 shared layers x 4 iterations, OFT action head, cross-attention sufficiency head"
"$loopvla" convert "$work/example-hf" -o "$work/example-loop.safetensors" \
  --anchor-layers 1 --loop-layers 2 --iterations 4 --action-tokens 8 --chunk 8 --action-dim 7 \
  --sufficiency-tokens 3 --sufficiency-head cross_attention --seed 7
"$loopvla" inspect "$work/example-loop.safetensors" --seq-len 64 | head -6

echo "== 4. one control step per recipe (prompt of 40 tokens, then 8 action and 3 sufficiency placeholders: ids 254, 255)"
tokens="$(seq -s, 1 40),$(printf '254,%.0s' $(seq 8))$(printf '255,%.0s' $(seq 2))255"
for recipe in fixed:2 optimal adaptive:0.68 adaptive:0.95; do
  echo "-- recipe $recipe"
  "$loopvla" run "$work/example-loop.safetensors" --tokens "$tokens" --recipe "$recipe" -o "$work/step-$recipe.safetensors"
done
echo "== done: outputs hold actions [iterations, 8, 7], halting_s, halting_p, remaining, selected_iteration, action, iterations_run"
