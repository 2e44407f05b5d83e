#!/usr/bin/env bash
# The vision tower's time for two 256x256 views at the Qwen3-VL-2B shapes, loopvla against PyTorch
# fp32 and bf16 in the same run (bench/peers/tower_peers.py says how each is timed).
#   bench/tower_peers.sh [BUILD_DIR]      RUNS (default 3), THREADS (default 2)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
work="$build/bench-tower"
mkdir -p "$work"
[ -d "$work/hf" ] || "$build/cli/loopvla" synth --preset qwen3-vl-2b --layers 3 --dtype bf16 --seed 1 -o "$work/hf" > /dev/null
/usr/bin/python3 "$root/bench/peers/tower_peers.py" --loopvla "$build/cli/loopvla" --bench-tower "$build/bench/bench_tower" --model "$work/hf" --work "$work" \
  --runs "${RUNS:-3}" --threads "${THREADS:-2}"
