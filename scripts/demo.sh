#!/usr/bin/env bash
# The main job on the bundled example model: installs what is missing, builds loopvla, synthesizes
# the example checkpoint (seeded, so every machine gets the same bytes) and inspects it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
bash "$root/scripts/build.sh" -DLOOPVLA_TESTS=OFF -DLOOPVLA_BENCH=OFF
loopvla="$root/build/cli/loopvla"
work="$root/build/demo"
mkdir -p "$work"

echo "== 1. synthesize the example model (Qwen3-VL layout, tiny shapes)"
"$loopvla" synth --preset tiny --arch qwen3-vl --dtype bf16 --seed 7 -o "$work/example-hf"
echo "== 2. inspect it, reading every value"
"$loopvla" inspect "$work/example-hf" --check-values
