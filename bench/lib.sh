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
