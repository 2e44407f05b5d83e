# The runtime's source files, listed once. runtime/CMakeLists.txt builds loopvla's own runtime
# libraries from these lists and every generated project's CMakeLists.txt includes this same file
# (codegen embeds the files named here), so adding a runtime source edits only this file.
# Paths are relative to runtime/.

# Kernels compiled for the target ISA (LOOPVLA_FAST_KERNEL_OPTIONS: the vector paths).
set(LOOPVLA_RUNTIME_ISA_KERNELS
  kernels/attention.cpp
  kernels/linear.cpp
  kernels/linear_bf16.cpp
)
# Kernels compiled portably (LOOPVLA_KERNEL_OPTIONS).
set(LOOPVLA_RUNTIME_PORTABLE_KERNELS
  kernels/bf16.cpp
  kernels/elementwise.cpp
  kernels/reference.cpp
  kernels/rope.cpp
  kernels/rows.cpp
)
# libpolicy.a beyond the kernels: what policy_step needs at run time.
set(LOOPVLA_RUNTIME_POLICY_SOURCES
  halting.cpp
  mapped_file.cpp
  packed_weights.cpp
  thread_pool.cpp
)
# The C API (policy_api.h), the same for every model but compiled against one model's policy.h:
# in each generated project's libpolicy.a, and in loopvla's tests against a hand-written model
# (tests/policy_api/).
set(LOOPVLA_RUNTIME_MODEL_API_SOURCES
  policy_api.cpp
)
# Host tensors and position ids: the policy program and loopvla itself.
set(LOOPVLA_RUNTIME_HOST_SOURCES
  dtype.cpp
  host_tensor.cpp
  positions.cpp
)
# Camera frames to pixel_values (Qwen2-VL's image processor, no OpenCV): the policy program and loopvla.
set(LOOPVLA_RUNTIME_PREPROCESS_SOURCES
  preprocess/bicubic_antialias.cpp
  preprocess/image_preprocess.cpp
  preprocess/smart_resize.cpp
)
# Safetensors files read without trusting them, atomic writes, the run/verify tensor files.
set(LOOPVLA_RUNTIME_IO_SOURCES
  io/atomic_file.cpp
  io/safetensors.cpp
  io/safetensors_writer.cpp
  io/tensor_io.cpp
  io/utf8.cpp
)
# Text to token ids (Qwen byte-level BPE) and the Qwen3-VL prompt. Needs PCRE2 and utf8proc, so
# it is its own library (loopvla_tokenizer); generated projects do not compile it yet.
set(LOOPVLA_RUNTIME_TOKENIZER_SOURCES
  tokenizer/bpe.cpp
  tokenizer/byte_level.cpp
  tokenizer/flat_tables.cpp
  tokenizer/json_scan.cpp
  tokenizer/qwen3_vl_prompt.cpp
  tokenizer/split_regex.cpp
  tokenizer/tokenizer.cpp
  tokenizer/tokenizer_load.cpp
)
set(LOOPVLA_RUNTIME_TOKENIZER_HEADERS
  tokenizer/bpe.h
  tokenizer/byte_level.h
  tokenizer/flat_tables.h
  tokenizer/json_scan.h
  tokenizer/qwen3_vl_prompt.h
  tokenizer/split_regex.h
  tokenizer/tokenizer.h
)
# The generated policy program's main (built only in generated projects).
set(LOOPVLA_RUNTIME_PROGRAM_SOURCES
  policy_main.cpp
)
set(LOOPVLA_RUNTIME_HEADERS
  dtype.h
  error.h
  exec_context.h
  halting.h
  host_tensor.h
  kernels.h
  kernels/bf16_math.h
  kernels/internal.h
  kernels/simd.h
  mapped_file.h
  packed_weights.h
  policy_api.h
  policy_model.h
  positions.h
  thread_pool.h
  io/atomic_file.h
  io/byte_sink.h
  io/safetensors.h
  io/safetensors_writer.h
  io/tensor_io.h
  io/utf8.h
  preprocess/bicubic_antialias.h
  preprocess/image_preprocess.h
  preprocess/rgb_image.h
  preprocess/smart_resize.h
)
# The vision tower's own kernels (Qwen3-VL: position grid, 2-D RoPE, per-frame attention).
list(APPEND LOOPVLA_RUNTIME_PORTABLE_KERNELS kernels/vision_attention.cpp kernels/vision_position.cpp)
list(APPEND LOOPVLA_RUNTIME_HEADERS vision_kernels.h)
set(LOOPVLA_RUNTIME_KERNELS ${LOOPVLA_RUNTIME_ISA_KERNELS} ${LOOPVLA_RUNTIME_PORTABLE_KERNELS})
# Everything a generated project copies, sources.cmake itself included.
set(LOOPVLA_RUNTIME_ALL_FILES sources.cmake ${LOOPVLA_RUNTIME_KERNELS} ${LOOPVLA_RUNTIME_POLICY_SOURCES}
  ${LOOPVLA_RUNTIME_MODEL_API_SOURCES} ${LOOPVLA_RUNTIME_HOST_SOURCES} ${LOOPVLA_RUNTIME_IO_SOURCES} ${LOOPVLA_RUNTIME_PREPROCESS_SOURCES}
  ${LOOPVLA_RUNTIME_PROGRAM_SOURCES} ${LOOPVLA_RUNTIME_HEADERS})
