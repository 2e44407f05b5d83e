# Shared by the bench scripts: timing with peak anonymous memory, and medians.

# Runs a command, printing "seconds peak_rss_anon_kib" (RssAnon polled every 5 ms: heap and
# stacks, not the file-backed pages of mappings).
measure() {
  local start end pid peak=0 cur
  start=$(date +%s.%N)
  "$@" > /dev/null &
  pid=$!
  while kill -0 "$pid" 2> /dev/null; do
    cur=$(awk '/^RssAnon/ {print $2}' "/proc/$pid/status" 2> /dev/null || echo 0)
    [ -n "$cur" ] && [ "$cur" -gt "$peak" ] && peak=$cur
    sleep 0.005
  done
  wait "$pid"
  end=$(date +%s.%N)
  echo "$(echo "$end - $start" | bc -l) $peak"
}

median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

# Writes the qwen3-vl-2b synth checkpoint (BF16, seed 1) into DIR unless it is there already.
#   ensure_2b_checkpoint LOOPVLA DIR [extra synth flags, e.g. --layers 8]
ensure_2b_checkpoint() {
  local loopvla="$1" dir="$2"
  shift 2
  if [ ! -f "$dir/config.json" ]; then
    echo "generating $dir (once)" >&2
    "$loopvla" synth --preset qwen3-vl-2b --dtype bf16 --seed 1 "$@" -o "$dir" > /dev/null
  fi
}
