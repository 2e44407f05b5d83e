#!/usr/bin/env bash
# One Qwen3-VL-2B decoder layer (hidden 2048, 16/8 heads, head_dim 128, FFN 6144, SwiGLU, RMSNorm
# eps 1e-6, qk-norm, RoPE theta 5e6 at positions 0..S-1, causal), the same weights and inputs,
# run one runner after another on this machine at S = 64, 256, 1024 (--quick: 64 only):
#   loopvla-f32 / -bf16 / -int8  the interpreter (bench/peers/loopvla_layer.cpp) on a one-layer synth
#                                model converted to loop form (0 anchors, 1 loop layer, 1 iteration,
#                                no heads) and optimized (default passes; --precision bf16 when
#                                `loopvla optimize --help` lists it; --quantize int8)
#   ort-f32                      ONNX Runtime (npm onnxruntime-node, CPU EP) on an ONNX graph of the
#                                layer that bench/peers/layer_peers.py writes with python3-onnx
#   torch-f32 / torch-bf16       Debian's python3-torch, plain ops (bf16: oneDNN)
#   onednn-f32 / onednn-bf16     oneDNN matmul on the layer's four GEMMs only (qkv, o, gate_up,
#                                down), weights reordered once (bench/peers/onednn_matmul.cpp)
#   loopvla-gemms-f32 / -bf16    our GEMMs on the same four shapes, timed the same way
#                                (bench_gemm --layer S; bf16: x is f32 and rounded in the call,
#                                where oneDNN is handed bf16)
# Every runner computes final_norm(layer(x)) (the model's final RMSNorm is part of loopvla's graph;
# it is S*2048 multiply-adds) except oneDNN (GEMMs only). Prints one table: median ms per layer,
# GFLOP/s, the speed ratio to ORT f32 and to PyTorch bf16 measured in this run, threads, peak RSS,
# and each output's cosine / max abs difference against loopvla-f32's. The machine is shared and
# noisy: only ratios from one run mean anything.
#
#   bench/peers.sh [--quick] [--build DIR] [--loopvla BIN] [--work DIR] [--threads N]
# DIR: a loopvla build with bench_peer_loopvla (default: build/); BIN: the loopvla CLI used to synth,
# convert and optimize (default: DIR/cli/loopvla). Installs what it needs if missing: apt
# python3-onnx, python3-torch, libdnnl-dev; npm onnxruntime-node into WORK/node_modules.
# RUNS_64 / RUNS_256 / RUNS_1024 (timed runs, after one warm-up; default 7 / 5 / 3) and
# SKIP (space-separated runner names, or runner@S) trim it.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="$root/build"
loopvla=""
work=""
threads=2
seqs=(64 256 1024)
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) seqs=(64) ;;
    --build) build="$(cd "$2" && pwd)"; shift ;;
    --loopvla) loopvla="$2"; shift ;;
    --work) work="$2"; shift ;;
    --threads) threads="$2"; shift ;;
    *) echo "usage: bench/peers.sh [--quick] [--build DIR] [--loopvla BIN] [--work DIR] [--threads N]" >&2; exit 2 ;;
  esac
  shift
done
loopvla="${loopvla:-$build/cli/loopvla}"
work="${work:-$build/bench-peers}"
peer="$build/bench/bench_peer_loopvla"
py=/usr/bin/python3  # Debian's interpreter: its python3-* packages, whatever python3 is first on PATH
peers="$root/bench/peers"
mkdir -p "$work"
for f in "$loopvla" "$peer" "$build/bench/bench_gemm"; do
  [ -x "$f" ] || { echo "peers.sh: $f not found (build with -DLOOPVLA_BENCH=ON)" >&2; exit 1; }
done
log() { echo "== $*" >&2; }

# ---- what the peers need -------------------------------------------------------------------
apt_missing=()
"$py" -c "import onnx" 2> /dev/null || apt_missing+=(python3-onnx)
"$py" -c "import torch" 2> /dev/null || apt_missing+=(python3-torch)
[ -f /usr/include/dnnl.hpp ] || apt_missing+=(libdnnl-dev)
if [ ${#apt_missing[@]} -gt 0 ]; then
  log "apt-get install ${apt_missing[*]}"
  apt-get install -y "${apt_missing[@]}" > "$work/apt.log" 2>&1 || { apt-get update > /dev/null && apt-get install -y "${apt_missing[@]}" > "$work/apt.log" 2>&1; }
fi
ort_module="$work/node_modules/onnxruntime-node"
if [ ! -f "$ort_module/package.json" ]; then
  log "npm install onnxruntime-node into $work"
  # --ignore-scripts: the package bundles the CPU library; its install script only fetches the
  # CUDA provider, from a host outside the npm registry.
  npm install --prefix "$work" --no-audit --no-fund --ignore-scripts onnxruntime-node@1 > "$work/npm.log" 2>&1
fi
onednn="$work/onednn_matmul"
if [ ! -x "$onednn" ] || [ "$peers/onednn_matmul.cpp" -nt "$onednn" ]; then
  log "building $onednn"
  g++ -O2 -std=c++17 "$peers/onednn_matmul.cpp" -o "$onednn" -ldnnl
fi

# ---- the model: one synth 2B layer, loop form, optimized -------------------------------------
model="$work/qwen3-vl-2b-1layer"
if [ ! -f "$model/config.json" ]; then
  log "synth one qwen3-vl-2b layer"
  "$loopvla" synth --preset qwen3-vl-2b --layers 1 --dtype bf16 --seed 1 -o "$model" > /dev/null
fi
loop="$work/loop-1x1.safetensors"
if [ ! -f "$loop" ] || [ "$model/model.safetensors" -nt "$loop" ]; then
  log "convert (0 anchors, 1 loop layer, 1 iteration, no heads)"
  "$loopvla" convert "$model" -o "$loop" --anchor-layers 0 --loop-layers 1 --iterations 1 --no-heads > /dev/null
fi
variants=("f32:" "int8:--quantize int8")
if "$loopvla" optimize --help 2>&1 | grep -q -- '--precision'; then variants+=("bf16:--precision bf16"); fi
loopvla_runners=()
for v in "${variants[@]}"; do
  name="${v%%:*}" flags="${v#*:}"
  out="$work/loop-1x1-$name.safetensors"
  if [ ! -f "$out" ] || [ "$loop" -nt "$out" ] || [ "$loopvla" -nt "$out" ]; then
    log "optimize $flags"
    # shellcheck disable=SC2086
    "$loopvla" optimize "$loop" -o "$out" $flags > /dev/null
  fi
  loopvla_runners+=("loopvla-$name")
done
threads_note="bench_peer_loopvla passes --threads to the interpreter when its constructor takes a count"
"$loopvla" run --help 2>&1 | grep -q -- '--threads' && threads_note="loopvla run lists --threads; $threads_note"

log "inputs and the ONNX graph"
"$py" "$peers/layer_peers.py" prepare "$model" "$work" "${seqs[@]}"

# ---- the runs --------------------------------------------------------------------------------
results="$work/results.jsonl"
: > "$results"
rm -f "$work"/out_*.f32 "$work"/err_*.log
skipped() { case " ${SKIP:-} " in *" $1 "*|*" $1@$2 "*) return 0 ;; esac; return 1; }
# record RUNNER S COMMAND...: runs it and appends its JSON line, tagged with the runner and S, to
# the results (a failure is recorded as the last line of its stderr).
record() {
  local runner="$1" s="$2" err="$work/err_$1_$2.log" line
  shift 2
  if skipped "$runner" "$s"; then return; fi
  log "S=$s $runner"
  line=$("$@" 2> "$err" | tail -1) || line=""
  RUNNER="$runner" S="$s" LINE="$line" ERR="$err" "$py" -c '
import json, os
r = {"runner": os.environ["RUNNER"], "S": int(os.environ["S"])}
try:
    r.update(json.loads(os.environ["LINE"]))
except ValueError:
    lines = open(os.environ["ERR"]).read().strip().splitlines()
    r["error"] = (lines[-1] if lines else "no output")[:100]
print(json.dumps(r))' >> "$results"
}
runs_for() {
  local v="RUNS_$1"
  if [ -n "${!v:-}" ]; then echo "${!v}"; elif [ "$1" -le 64 ]; then echo 7; elif [ "$1" -le 256 ]; then echo 5; else echo 3; fi
}
for s in "${seqs[@]}"; do
  runs=$(runs_for "$s")
  for r in "${loopvla_runners[@]}"; do
    record "$r" "$s" "$peer" "$work/loop-1x1-${r#loopvla-}.safetensors" --input "$work/x_$s.f32" --seq "$s" \
      --runs "$runs" --warmup 1 --threads "$threads" --output "$work/out_${r}_$s.f32"
  done
  record ort-f32 "$s" node "$peers/ort_layer.cjs" "$ort_module" "$work" "$s" "$runs" 1 "$threads"
  for d in f32 bf16; do
    record "torch-$d" "$s" "$py" "$peers/layer_peers.py" torch "$model" "$work" "$s" "$d" "$runs" 1 "$threads"
  done
  for d in f32 bf16; do
    record "onednn-$d" "$s" env OMP_NUM_THREADS="$threads" "$onednn" "$s" "$runs" 1 "$d"
    record "loopvla-gemms-$d" "$s" "$build/bench/bench_gemm" "$runs" --layer "$s" --precision "$d" --threads "$threads"
  done
done

echo
echo "One Qwen3-VL-2B decoder layer, $threads threads ($(nproc) online cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'))"
echo "loopvla: $loopvla ($threads_note); results: $results"
echo
"$py" "$peers/layer_peers.py" table "$results" "$work"
