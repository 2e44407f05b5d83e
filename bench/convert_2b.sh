#!/usr/bin/env bash
# `loopvla convert` at 3⊗8 on the qwen3-vl-2b synth checkpoint (BF16, ~3.4 GB) against reading the
# input once with cat (warm cache) and writing the output's size with dd, same script. Prints the
# times, the ratio to the read, and the peak anonymous memory (RssAnon), then the inspect report.
# Every timed command starts after `sync` with the previous output removed: otherwise the
# writeback of the last run's 1.6 GB throttles the next writer, and replacing the old output
# unlinks it inside the timed rename (both cost seconds on a VM, and neither is this run's work).
#   bench/convert_2b.sh [BUILD_DIR] [DATA_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
data="${2:-$build/bench-data}"
loopvla="$build/cli/loopvla"
model="$data/qwen3-vl-2b-bf16"
out="$data/qwen3-vl-2b-3x8.safetensors"
runs="${RUNS:-5}"

source "$root/bench/lib.sh"
ensure_2b_checkpoint "$loopvla" "$model"

cat "$model/model.safetensors" > /dev/null
cat_t=(); conv_t=(); dd_t=(); peaks=()
for _ in $(seq "$runs"); do
  sync; read -r t _ < <(measure cat "$model/model.safetensors"); cat_t+=("$t")
  rm -f "$out"; sync
  read -r t p < <(measure "$loopvla" convert "$model" -o "$out" --anchor-layers 4 --loop-layers 3 --iterations 8); conv_t+=("$t"); peaks+=("$p")
  size=$(stat -c %s "$out")
  sync; read -r t _ < <(measure dd if=/dev/zero of="$out.dd" bs=1M count=$((size / 1048576)) status=none); dd_t+=("$t")
  rm -f "$out.dd"
done
c=$(printf '%s\n' "${cat_t[@]}" | median); v=$(printf '%s\n' "${conv_t[@]}" | median); d=$(printf '%s\n' "${dd_t[@]}" | median)
peak=$(printf '%s\n' "${peaks[@]}" | sort -g | tail -1)
printf 'read input once (cat)      %.3f s\n' "$c"
printf 'write output size (dd)     %.3f s\n' "$d"
printf 'convert 3x8                %.3f s (median of %d)\n' "$v" "$runs"
printf 'runs (cat / convert)       %s / %s\n' "${cat_t[*]}" "${conv_t[*]}"
printf 'ratio convert / read       %.2fx (target <= 2x)\n' "$(echo "$v / $c" | bc -l)"
printf 'ratio convert / (read+write) %.2fx\n' "$(echo "$v / ($c + $d)" | bc -l)"
printf 'peak RssAnon               %.1f MB (target < 1 GB)\n' "$(echo "$peak / 1024" | bc -l)"
"$loopvla" inspect "$out" | head -6
