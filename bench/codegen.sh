#!/usr/bin/env bash
# Generated runtime of the bundled example model (scripts/demo.sh's model, optimized): size of the
# policy binary and of libpolicy.a (weights excluded: they are weights.bin), start-up time
# (policy_open: map + check the header + bind; the payload checksum is `policy --check-weights`),
# and one control step, against the interpreter (`loopvla run`) end to end on the same inputs,
# same script. Targets: binary <= 2 MB, open <= 50 ms.
#   bench/codegen.sh [BUILD_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
loopvla="$build/cli/loopvla"
work="$build/bench-codegen"
runs="${RUNS:-7}"
source "$root/bench/lib.sh"
mkdir -p "$work" && cd "$work"

"$loopvla" synth --preset tiny --arch qwen3-vl --dtype bf16 --seed 7 -o hf > /dev/null
"$loopvla" convert hf -o loop.safetensors --anchor-layers 1 --loop-layers 2 --iterations 4 --action-tokens 8 --chunk 8 --action-dim 7 \
  --sufficiency-tokens 3 --sufficiency-head cross_attention --seed 7 > /dev/null
"$loopvla" optimize loop.safetensors -o opt.safetensors > /dev/null
"$loopvla" build opt.safetensors -o rt > /dev/null
"$loopvla" verify opt.safetensors rt --random-inputs --seed 1 --seq-len 200 --save-inputs inputs.safetensors --atol 0 --rtol 0 | tail -1

opens=(); steps=(); policy_t=(); run_t=()
for _ in $(seq "$runs"); do
  line=$(rt/build/policy --inputs inputs.safetensors -o out.safetensors --repeat 20)
  opens+=("$(echo "$line" | sed -E 's/.*open ([0-9.]+) ms.*/\1/')")
  steps+=("$(echo "$line" | sed -E 's/.*step ([0-9.]+) ms.*/\1/')")
  read -r t _ < <(measure rt/build/policy --inputs inputs.safetensors -o out.safetensors); policy_t+=("$t")
  read -r t _ < <(measure "$loopvla" run opt.safetensors --inputs inputs.safetensors -o run.safetensors); run_t+=("$t")
done
open_ms=$(printf '%s\n' "${opens[@]}" | median); step_ms=$(printf '%s\n' "${steps[@]}" | median)
p=$(printf '%s\n' "${policy_t[@]}" | median); r=$(printf '%s\n' "${run_t[@]}" | median)
binary=$(stat -c %s rt/build/policy); library=$(stat -c %s rt/build/libpolicy.a); weights=$(stat -c %s rt/weights.bin)
printf 'policy binary   %8d bytes (%.2f MB; target <= 2 MB)   libpolicy.a %d bytes   weights.bin %d bytes\n' "$binary" "$(echo "$binary / 1048576" | bc -l)" "$library" "$weights"
printf 'open            %8.2f ms median of %d (target <= 50 ms)\n' "$open_ms" "$runs"
printf 'step            %8.3f ms median (200-token prompt + 11 placeholders, default recipe)\n' "$step_ms"
printf 'end to end      policy %.3f s vs loopvla run %.3f s: %.2fx faster (process start, load, one step)\n' "$p" "$r" "$(echo "$r / $p" | bc -l)"
