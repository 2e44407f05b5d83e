#!/usr/bin/env bash
# CTest fixture for tests/codegen_test.cpp: builds the generated runtimes once for all its tests.
#   build_projects.sh LOOPVLA CXX WORK TEST_DATA
# WORK/bundled-*: the bundled example model (scripts/demo.sh's: tiny Qwen3-VL synth, 1 + 2x4,
#   cross-attention sufficiency head), optimized with the default passes, built; bundled-int4-*:
#   the same loop model quantized int4:g32.
# WORK/small-*:   a loop model with realistic proportions (the `small` synth: hidden 256, 8 layers,
#   GQA 8:2, head_dim 64), 2 anchors + 3 shared x 4, MLP sufficiency head, int8 weights, built;
#   small-f32-* the same loop model optimized without quantization, small-bf16-* with
#   --precision bf16 (its shapes are large enough that the kernels run threaded).
# WORK/qwen2-rt:   the plain decoder of the tests/data/hf-tiny/qwen2 fixture (hidden states, logits).
# WORK/tied-rt:    the plain decoder of a tiny BF16 qwen3 synth (tied-hf), whose lm_head is the
#   embedding table: bf16 rows for the embedding beside the lm_head's linear entry.
# WORK/vision-rt:  a tiny Qwen3-VL loop model with its vision tower for two views, taking camera frames;
#   vision-int8-rt the same optimized with --quantize int8 --quantize-tower.
# WORK/starvla-rt: a tiny StarVLA LoopOFT run (tests/reference/make_starvla_run.py: L=3, N=8, f32
#   .safetensors, stop threshold 0.2) converted and built with the model file's own assets: the
#   tokenizer, 2 views of 224x224 frames, un-normalized actions (tests/codegen_starvla_test.cpp).
# WORK/inputs.safetensors: random inputs for the bundled model.
# WORK/alloc_check: tests/codegen/alloc_check.cpp linked against the bundled libpolicy.a;
#   WORK/alloc_check_small against small-rt's, WORK/alloc_check_vision against vision-rt's (frames in).
set -euo pipefail
loopvla="$1"; cxx="$2"; work="$3"; data="$4"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
rm -rf "$work" && mkdir -p "$work" && cd "$work"
# The six projects compile the same runtime sources (each its own copy): let ccache (setup.sh
# installs it) compile them once. Paths are made relative to WORK and the build directory is left
# out of the hash, so the copies in bundled-rt/, small-rt/, ... hit one cache entry.
if [ -z "${CMAKE_CXX_COMPILER_LAUNCHER:-}" ] && command -v ccache > /dev/null; then
  export CMAKE_CXX_COMPILER_LAUNCHER=ccache CCACHE_BASEDIR="$work" CCACHE_NOHASHDIR=1
fi

"$loopvla" synth --preset tiny --arch qwen3-vl --dtype bf16 --seed 7 -o bundled-hf > /dev/null
"$loopvla" convert bundled-hf -o bundled-loop.safetensors --anchor-layers 1 --loop-layers 2 --iterations 4 --action-tokens 8 \
  --chunk 8 --action-dim 7 --sufficiency-tokens 3 --sufficiency-head cross_attention --seed 7 > /dev/null
"$loopvla" optimize bundled-loop.safetensors -o bundled-opt.safetensors > /dev/null
"$loopvla" build bundled-opt.safetensors -o bundled-rt > /dev/null
"$loopvla" optimize bundled-loop.safetensors -o bundled-int4-opt.safetensors --quantize int4:g32 > /dev/null
"$loopvla" build bundled-int4-opt.safetensors -o bundled-int4-rt > /dev/null

"$loopvla" synth --preset small --arch qwen3 --dtype bf16 --seed 11 -o small-hf > /dev/null
"$loopvla" convert small-hf -o small-loop.safetensors --anchor-layers 2 --loop-layers 3 --iterations 4 --action-tokens 8 \
  --chunk 8 --action-dim 7 --sufficiency-tokens 3 --sufficiency-head mlp --mask structured --action-bidirectional --seed 11 > /dev/null
"$loopvla" optimize small-loop.safetensors -o small-opt.safetensors --quantize int8 > /dev/null
"$loopvla" build small-opt.safetensors -o small-rt --max-seq-len 256 > /dev/null
"$loopvla" optimize small-loop.safetensors -o small-f32-opt.safetensors > /dev/null
"$loopvla" build small-f32-opt.safetensors -o small-f32-rt --max-seq-len 256 > /dev/null
"$loopvla" optimize small-loop.safetensors -o small-bf16-opt.safetensors --precision bf16 > /dev/null
"$loopvla" build small-bf16-opt.safetensors -o small-bf16-rt --max-seq-len 256 > /dev/null

"$loopvla" build "$data/hf-tiny/qwen2" -o qwen2-rt > /dev/null
"$loopvla" synth --preset tiny --arch qwen3 --dtype bf16 --seed 13 -o tied-hf > /dev/null
"$loopvla" build tied-hf -o tied-rt --max-seq-len 64 > /dev/null

# The vision tower in a generated runtime: the tiny Qwen3-VL synth (f32) converted for two 16x16
# views (grids 1x4x4), taking 20x12 camera frames that the runtime's preprocessing resizes.
"$loopvla" synth --preset tiny --arch qwen3-vl --dtype f32 --seed 5 -o vision-hf > /dev/null
cat > vision-hf/preprocessor_config.json << 'EOF'
{"patch_size": 4, "merge_size": 2, "temporal_patch_size": 2, "min_pixels": 256, "max_pixels": 65536,
 "image_mean": [0.48145466, 0.4578275, 0.40821073], "image_std": [0.26862954, 0.26130258, 0.27577711]}
EOF
"$loopvla" convert vision-hf -o vision-loop.safetensors --anchor-layers 2 --loop-layers 1 --iterations 4 --image-grid 1x4x4,1x4x4 --seed 5 > /dev/null
"$loopvla" build vision-loop.safetensors -o vision-rt --assets vision-hf --image-size 20x12 --views 2 --max-seq-len 64 > /dev/null
# The same with int8 linears in the decoder and in the tower (--quantize-tower).
"$loopvla" optimize vision-loop.safetensors -o vision-int8.safetensors --quantize int8 --quantize-tower > /dev/null
"$loopvla" build vision-int8.safetensors -o vision-int8-rt --assets vision-hf --image-size 20x12 --views 2 --max-seq-len 64 > /dev/null

# A StarVLA policy: its run, converted; built from the model file alone (assets and frame size in it).
/usr/bin/python3 "$here/../reference/make_starvla_run.py" starvla --layers-per-block 3 --loops 8 --dtype f32 --format safetensors \
  --stop-threshold 0.2 --seed 2 > /dev/null
"$loopvla" convert starvla/run --base-model starvla/base -o starvla-policy.safetensors > /dev/null
"$loopvla" build starvla-policy.safetensors -o starvla-rt > /dev/null

# A saved input file for the tests that run the policy program directly (verify writes it).
"$loopvla" verify bundled-opt.safetensors bundled-rt --random-inputs --seed 1 --seq-len 40 --save-inputs inputs.safetensors > /dev/null
"$cxx" -std=c++20 -O2 -Wall -Wextra -Werror -pthread -I bundled-rt "$here/alloc_check.cpp" bundled-rt/build/libpolicy.a -o alloc_check
"$cxx" -std=c++20 -O2 -Wall -Wextra -Werror -pthread -I small-rt "$here/alloc_check.cpp" small-rt/build/libpolicy.a -o alloc_check_small
"$cxx" -std=c++20 -O2 -Wall -Wextra -Werror -pthread -I vision-rt "$here/alloc_check.cpp" vision-rt/build/libpolicy.a -o alloc_check_vision
echo "built bundled-rt, bundled-int4-rt, small-rt, small-f32-rt, small-bf16-rt, qwen2-rt, tied-rt, vision-rt, vision-int8-rt, starvla-rt and the alloc checks in $work"
