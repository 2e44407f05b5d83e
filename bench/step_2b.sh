#!/usr/bin/env bash
# The whole Qwen3-VL-2B control step at S = 256 through generated runtimes (issue 13's step
# targets), one after another in this script: the 3⊗8 loop policy (4 anchors + 3 shared layers,
# seeded heads; optimize --precision bf16) at fixed:1 (7 layer applications), fixed:2 (10) and
# fixed:8 (28), and the 28 plain layers of the source (identity conversion: 28 loop layers x 1
# iteration, no heads; the same bf16 optimization), plus open time and peak RSS. Text-only prompt
# (the decoder's cost; the tower is bench/tower_peers.sh). Also the same loop with int8 linears
# (optimize --quantize int8: the int8 x int8 GEMM), the fastest form on a CPU without AMX. Then
# the step a robot's two cameras take: the same loop converted with the vision tower for two
# 256x256 views (--image-grid 1x16x16,1x16x16: 512 patches, 128 image tokens of the 256), tower
# and DeepStack included: bf16; int8 decoder linears with the tower in bf16; int8 in both
# (--quantize-tower).
#   bench/step_2b.sh [BUILD_DIR]      RUNS (steps timed per recipe, default 3), THREADS (default 2)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
loopvla="$build/cli/loopvla"
work="$build/bench-step-2b"
runs="${RUNS:-3}"
threads="${THREADS:-2}"
source "$root/bench/lib.sh"
mkdir -p "$work" && cd "$work"
ensure_2b_checkpoint "$loopvla" hf

# Models once; runtimes again whenever the CLI (which embeds the runtime's sources) is newer.
if [ ! -f loop-bf16.safetensors ] || [ ! -f loop-int8.safetensors ]; then
  "$loopvla" convert hf -o loop.safetensors --anchor-layers 4 --loop-layers 3 --iterations 8 --seed 1 > /dev/null
  "$loopvla" optimize loop.safetensors --precision bf16 -o loop-bf16.safetensors > /dev/null
  "$loopvla" optimize loop.safetensors --quantize int8 -o loop-int8.safetensors > /dev/null
  rm -f loop.safetensors
fi
if [ ! -f plain-bf16.safetensors ]; then
  "$loopvla" convert hf -o plain.safetensors --anchor-layers 0 --loop-layers 28 --iterations 1 --no-heads > /dev/null
  "$loopvla" optimize plain.safetensors --precision bf16 -o plain-bf16.safetensors > /dev/null
  rm -f plain.safetensors
fi
if [ ! -f views-bf16.safetensors ] || [ ! -f views-int8.safetensors ] || [ ! -f views-int8t.safetensors ]; then
  "$loopvla" convert hf -o views.safetensors --anchor-layers 4 --loop-layers 3 --iterations 8 --seed 1 --image-grid 1x16x16,1x16x16 > /dev/null
  "$loopvla" optimize views.safetensors --precision bf16 -o views-bf16.safetensors > /dev/null
  "$loopvla" optimize views.safetensors --precision bf16 --quantize int8 -o views-int8.safetensors > /dev/null
  "$loopvla" optimize views.safetensors --precision bf16 --quantize int8 --quantize-tower -o views-int8t.safetensors > /dev/null
  rm -f views.safetensors
fi
for rt in loop-bf16 loop-int8 plain-bf16 views-bf16 views-int8 views-int8t; do
  if [ ! -x "$rt-rt/build/policy" ] || [ "$loopvla" -nt "$rt-rt/build/policy" ]; then
    rm -rf "$rt-rt"
    "$loopvla" build "$rt.safetensors" -o "$rt-rt" --max-seq-len 256 > /dev/null
  fi
done
# 256-token prompts valid for each model (the loop model's holds its placeholders).
"$loopvla" verify loop-bf16.safetensors loop-bf16.safetensors --random-inputs --seed 1 --seq-len 245 --save-inputs loop-in.safetensors > /dev/null
"$loopvla" verify plain-bf16.safetensors plain-bf16.safetensors --random-inputs --seed 1 --seq-len 256 --save-inputs plain-in.safetensors > /dev/null
/usr/bin/python3 "$root/bench/peers/image_step_inputs.py" loop-in.safetensors views-in.safetensors --views 2 --side 16

# "open X ms ... step Y ms" from the policy program; RSS from GNU time when present.
step() {  # RUNTIME INPUTS [--recipe R]
  local rt="$1" in="$2"
  shift 2
  rt_line=$("$rt/build/policy" --inputs "$in" -o out.safetensors --threads "$threads" --repeat "$runs" "$@")
  open=$(echo "$rt_line" | sed -E 's/.*open ([0-9.]+) ms.*/\1/')
  ms=$(echo "$rt_line" | sed -E 's/.*step ([0-9.]+) ms.*/\1/')
  read -r _ rss < <(measure "$rt/build/policy" --inputs "$in" -o out.safetensors --threads "$threads" "$@")
  echo "$open $ms $rss"
}
printf '%-44s %10s %10s %8s %14s\n' runner "open ms" "step ms" "Hz" "RssAnon MB"
declare -A step_ms
for recipe in fixed:1 fixed:2 fixed:8; do
  read -r open ms rss < <(step loop-bf16-rt loop-in.safetensors --recipe "$recipe")
  step_ms[$recipe]=$ms
  printf '%-44s %10s %10s %8.2f %14d\n' "3x8 loop bf16 $recipe" "$open" "$ms" "$(echo "1000 / $ms" | bc -l)" $((rss / 1024))
done
read -r open ms rss < <(step plain-bf16-rt plain-in.safetensors)
plain_ms=$ms
printf '%-44s %10s %10s %8.2f %14d\n' "28 plain layers bf16" "$open" "$ms" "$(echo "1000 / $ms" | bc -l)" $((rss / 1024))
for recipe in fixed:1 fixed:2 fixed:8; do
  read -r open ms rss < <(step loop-int8-rt loop-in.safetensors --recipe "$recipe")
  [ "$recipe" = fixed:2 ] && int8_fixed2=$ms
  printf '%-44s %10s %10s %8.2f %14d\n' "3x8 loop int8 $recipe" "$open" "$ms" "$(echo "1000 / $ms" | bc -l)" $((rss / 1024))
done
declare -A views_label=([views-bf16]="3x8 loop bf16" [views-int8]="3x8 loop int8 + bf16 tower" [views-int8t]="3x8 loop int8 + int8 tower")
for rt in views-bf16 views-int8 views-int8t; do
  for recipe in fixed:1 fixed:2; do
    read -r open ms rss < <(step "$rt-rt" views-in.safetensors --recipe "$recipe")
    label="${views_label[$rt]}, 2 views, $recipe"
    printf '%-44s %10s %10s %8.2f %14d\n' "$label" "$open" "$ms" "$(echo "1000 / $ms" | bc -l)" $((rss / 1024))
  done
done
echo "fixed:8 / 28 plain layers: $(echo "${step_ms[fixed:8]} / $plain_ms" | bc -l | cut -c1-5)x the time (target: within 1.05x); fixed:2 at $(echo "1000 / ${step_ms[fixed:2]}" | bc -l | cut -c1-5) Hz bf16, $(echo "1000 / $int8_fixed2" | bc -l | cut -c1-5) Hz int8 (target: 5 Hz); $threads threads"
