#!/usr/bin/env bash
# "Open fast, hold little" (issue 13, item 7), before and after in one run:
#  1. `loopvla verify` of the qwen3-vl-2b synth checkpoint (BF16) against its identity conversion
#     (--seq-len 64, --atol 0 --rtol 0: the identity must be bit for bit): wall time and peak RSS
#     (GNU time's maximum resident set: heap plus the mapped files' resident pages), against the
#     two files' size. Target: peak <= 1.5x the files, <= 20 s.
#  2. The generated runtime of the 4 + 3x8 loop model (optimize --precision bf16, build
#     --max-seq-len 256): policy_open's time (median of RUNS, warm page cache), and the time of
#     the payload checksum it no longer does (policy --check-weights). Target: open <= 0.5 s.
# BASE_BUILD (optional): a build of the commit before, run on the same data in the same run; its
# policy reports open through one step on inputs saved by verify (S = SEQ, default 16).
#   bench/open_and_verify.sh [BUILD_DIR] [BASE_BUILD_DIR]
#   LAYERS=8 bench/open_and_verify.sh ...   a cut of the checkpoint (the before side peaks near 19
#                                           GB at 28 layers: mind the machine's memory)
#   RUNTIME=0 bench/open_and_verify.sh ...  the verify part only (no runtime to generate and compile)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="$(cd "${1:-$root/build}" && pwd)"
base="${2:-}"
[ -n "$base" ] && base="$(cd "$base" && pwd)"
layers="${LAYERS:-28}"
runs="${RUNS:-5}"
seq="${SEQ:-16}"
data="$build/bench-data"
loopvla="$build/cli/loopvla"
source "$root/bench/lib.sh"
mkdir -p "$data"

if [ "$layers" = 28 ]; then
  model="$data/qwen3-vl-2b-bf16"
  ensure_2b_checkpoint "$loopvla" "$model"
else
  model="$data/qwen3-vl-2b-bf16-l$layers"
  ensure_2b_checkpoint "$loopvla" "$model" --layers "$layers"
fi
identity="$data/qwen3-vl-2b-l$layers-identity.safetensors"
[ -f "$identity" ] || "$loopvla" convert "$model" -o "$identity" --no-heads --anchor-layers 4 --loop-layers $((layers - 4)) --iterations 1 > /dev/null
files=$(( $(stat -c %s "$model/model.safetensors") + $(stat -c %s "$identity") ))

# "seconds peak_kib" of one verify by the loopvla at $1 (exit status checked: it must pass).
timed_verify() {
  local out
  out=$( { /usr/bin/time -f 'TIME %e %M' "$1" verify "$model" "$identity" --random-inputs --seed 1 --seq-len 64 --atol 0 --rtol 0 > /dev/null; } 2>&1)
  echo "$out" | awk '/^TIME/ {print $2, $3}'
}

echo "verify: $model vs its identity conversion ($layers layers, --seq-len 64, files $(echo "$files / 1000000000" | bc -l | cut -c1-5) GB)"
# Both files read once first (page cache): a verify that finds them evicted is a disk benchmark.
read -r cat_t _ < <(measure cat "$model/model.safetensors" "$identity")
printf '  reading both files (cat)  %.2f s\n' "$cat_t"
read -r new_t new_k < <(timed_verify "$loopvla")
printf '  after   %7.2f s   peak RSS %6.2f GB = %.2fx the files (target <= 1.5x, <= 20 s)\n' "$new_t" "$(echo "$new_k / 1048576" | bc -l)" \
  "$(echo "$new_k * 1024 / $files" | bc -l)"
if [ -n "$base" ]; then
  read -r old_t old_k < <(timed_verify "$base/cli/loopvla")
  printf '  before  %7.2f s   peak RSS %6.2f GB = %.2fx the files\n' "$old_t" "$(echo "$old_k / 1048576" | bc -l)" "$(echo "$old_k * 1024 / $files" | bc -l)"
  printf '  ratio   %.2fx faster, %.2fx less peak memory\n' "$(echo "$old_t / $new_t" | bc -l)" "$(echo "$old_k / $new_k" | bc -l)"
fi

[ "${RUNTIME:-1}" = 0 ] && exit 0
# The runtime: a 4 + 3x8 loop model of the same checkpoint, bf16, built by each loopvla.
loop="$data/qwen3-vl-2b-l$layers-3x8-bf16.safetensors"
if [ ! -f "$loop" ]; then
  "$loopvla" convert "$model" -o "$data/loop.tmp.safetensors" --anchor-layers 4 --loop-layers 3 --iterations 8 > /dev/null
  "$loopvla" optimize "$data/loop.tmp.safetensors" -o "$loop" --precision bf16 > /dev/null
  rm -f "$data/loop.tmp.safetensors"
fi
runtime() {  # runtime DIR LOOPVLA: builds once
  [ -x "$1/build/policy" ] || "$2" build "$loop" -o "$1" --max-seq-len 256 > /dev/null
}
runtime "$data/rt-l$layers-after" "$loopvla"
weights="$data/rt-l$layers-after/weights.bin"
cat "$weights" > /dev/null  # warm the page cache: both sides open from it
opens=(); checks=()
for _ in $(seq "$runs"); do
  line=$("$data/rt-l$layers-after/build/policy" --check-weights --weights "$weights")
  opens+=("$(echo "$line" | sed -E 's/.*open ([0-9.]+) ms.*/\1/')")
  checks+=("$(echo "$line" | sed -E 's/.*checksum ok \(([0-9.]+) ms\).*/\1/')")
done
open_ms=$(printf '%s\n' "${opens[@]}" | median); check_ms=$(printf '%s\n' "${checks[@]}" | median)
echo "runtime: $loop, weights.bin $(echo "$(stat -c %s "$weights") / 1000000000" | bc -l | cut -c1-5) GB"
printf '  after   open %8.2f ms (median of %d; target <= 500 ms); payload checksum on demand (--check-weights) %.0f ms\n' "$open_ms" "$runs" "$check_ms"
if [ -n "$base" ]; then
  runtime "$data/rt-l$layers-before" "$base/cli/loopvla"
  inputs="$data/rt-l$layers-inputs-s$seq.safetensors"
  [ -f "$inputs" ] || "$loopvla" verify "$loop" "$data/rt-l$layers-after" --random-inputs --seed 1 --seq-len "$seq" --save-inputs "$inputs" --recipe fixed:1 > /dev/null
  cat "$data/rt-l$layers-before/weights.bin" > /dev/null
  before=()
  for _ in $(seq "$runs"); do
    line=$("$data/rt-l$layers-before/build/policy" --inputs "$inputs" -o "$data/rt-l$layers-before/out.safetensors" --recipe fixed:1)
    before+=("$(echo "$line" | sed -E 's/.*open ([0-9.]+) ms.*/\1/')")
  done
  old_ms=$(printf '%s\n' "${before[@]}" | median)
  printf '  before  open %8.2f ms (median of %d; checksum over the payload inside open)\n' "$old_ms" "$runs"
  printf '  ratio   open %.0fx faster\n' "$(echo "$old_ms / $open_ms" | bc -l)"
fi
echo "(shared 2-core machine: $(uptime | sed 's/.*load/load/'))"
