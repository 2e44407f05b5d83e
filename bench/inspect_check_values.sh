#!/usr/bin/env bash
# inspect --check-values on the qwen3-vl-2b synth checkpoint (BF16, ~3.4 GB) against reading the
# file once with cat, warm page cache, same script. Prints both times, their ratio, and the peak
# anonymous memory (RssAnon: heap and stacks, not the file-backed pages of the mapping).
#   bench/inspect_check_values.sh [BUILD_DIR] [DATA_DIR]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${1:-$root/build}"
data="${2:-$build/bench-data}"
loopvla="$build/cli/loopvla"
model="$data/qwen3-vl-2b-bf16"
runs="${RUNS:-5}"

source "$root/bench/lib.sh"
ensure_2b_checkpoint "$loopvla" "$model"
file="$model/model.safetensors"
bytes=$(stat -c %s "$file")

cat "$file" > /dev/null  # warm the cache
cat_times=(); inspect_times=(); peaks=()
for _ in $(seq "$runs"); do
  read -r t _ < <(measure cat "$file")
  cat_times+=("$t")
  read -r t p < <(measure "$loopvla" inspect --check-values "$model")
  inspect_times+=("$t"); peaks+=("$p")
done
cat_median=$(printf '%s\n' "${cat_times[@]}" | median)
inspect_median=$(printf '%s\n' "${inspect_times[@]}" | median)
peak_kib=$(printf '%s\n' "${peaks[@]}" | sort -g | tail -1)

printf 'file            %s (%.2f GB)\n' "$file" "$(echo "$bytes / 1000000000" | bc -l)"
printf 'cat FILE        %.3f s (median of %d)\n' "$cat_median" "$runs"
printf 'inspect --check-values  %.3f s (median of %d)\n' "$inspect_median" "$runs"
printf 'ratio           %.2fx (target <= 1.2x)\n' "$(echo "$inspect_median / $cat_median" | bc -l)"
printf 'peak RssAnon    %.1f MB (target < 200 MB)\n' "$(echo "$peak_kib / 1024" | bc -l)"
