# The runtime's source files, listed once. runtime/CMakeLists.txt builds loopvla's own runtime
# libraries from these lists and every generated project's CMakeLists.txt includes this same file
# (codegen embeds the files named here), so adding a runtime source edits only this file.
# Paths are relative to runtime/.

# The ISA paths (runtime/kernels.h, "ISA paths"): the same kernel sources compiled once per path,
# each translation unit for its ISA; the kernels pick one at run time (kernels/isa.cpp).
set(LOOPVLA_RUNTIME_ISA_KERNELS
  kernels/isa_portable.cpp
  kernels/isa_avx2.cpp
  kernels/isa_avx512.cpp
  kernels/isa_avx512bf16.cpp
)
# Kernels compiled portably (LOOPVLA_KERNEL_OPTIONS).
set(LOOPVLA_RUNTIME_PORTABLE_KERNELS
  kernels/attention.cpp
  kernels/bf16.cpp
  kernels/elementwise.cpp
  kernels/isa.cpp
  kernels/linear.cpp
  kernels/reference.cpp
  kernels/rope.cpp
  kernels/rows.cpp
)
# Each x86-64 path's instruction sets (elsewhere every path compiles portably).
set(LOOPVLA_ISA_OPTIONS_avx2 -mavx2 -mfma)
set(LOOPVLA_ISA_OPTIONS_avx512 ${LOOPVLA_ISA_OPTIONS_avx2} -mavx512f -mavx512bw -mavx512dq -mavx512vl)
set(LOOPVLA_ISA_OPTIONS_avx512bf16 ${LOOPVLA_ISA_OPTIONS_avx512} -mavx512bf16 -mavx512vnni)
# Sets the kernels' per-file compile options in the calling directory, for the files as the
# caller's LOOPVLA_RUNTIME_*_KERNELS lists name them: `base` on all (what fixes the arithmetic),
# each path's instruction sets on its file, `extra` (LOOPVLA_FAST_KERNEL_OPTIONS) on the paths.
# Used by runtime/CMakeLists.txt and by every generated project, so both compile the same bits.
function(loopvla_kernel_options base extra)
  # The preprocessing computes pixel_values, which the interpreter and the runtime must agree on too.
  set_source_files_properties(${LOOPVLA_RUNTIME_PORTABLE_KERNELS} ${LOOPVLA_RUNTIME_PREPROCESS_SOURCES} PROPERTIES COMPILE_OPTIONS "${base}")
  set(x86 OFF)
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
    set(x86 ON)
  endif()
  foreach(file ${LOOPVLA_RUNTIME_ISA_KERNELS})
    set(options ${base})
    foreach(isa avx512bf16 avx512 avx2)
      if(x86 AND file MATCHES "isa_${isa}\\.cpp$")
        list(APPEND options ${LOOPVLA_ISA_OPTIONS_${isa}})
        break()
      endif()
    endforeach()
    list(APPEND options ${extra})
    set_source_files_properties(${file} PROPERTIES COMPILE_OPTIONS "${options}")
  endforeach()
endfunction()
# libpolicy.a beyond the kernels: what policy_step needs at run time (and, below, the preprocessing).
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
# it is its own library (loopvla_tokenizer); generated projects of a model with a tokenizer
# compile it into libpolicy.a with LOOPVLA_RUNTIME_INSTRUCTION_SOURCES.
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
# policy_set_instruction (policy_instruction.h): compiled against one model's policy.h, only in
# generated projects whose model carries a tokenizer.
set(LOOPVLA_RUNTIME_INSTRUCTION_SOURCES
  policy_instruction.cpp
)
# Image files (PNG/JPEG through libpng and libjpeg): the generated policy program's --image, when found.
set(LOOPVLA_RUNTIME_IMAGE_FILE_SOURCES
  preprocess/image_file.cpp
)
# The policy server (StarVLA's websocket protocol): loopvla_serve, needs Boost and msgpack-cxx
# (serve/serve_dependencies.cmake finds them), so it is its own library, linked only by what serves.
set(LOOPVLA_RUNTIME_SERVE_SOURCES
  serve/example_batch.cpp
  serve/message_router.cpp
  serve/msgpack_codec.cpp
  serve/policy_server.cpp
  serve/serve_handler.cpp
)
set(LOOPVLA_RUNTIME_SERVE_FILES ${LOOPVLA_RUNTIME_SERVE_SOURCES}
  serve/example_batch.h
  serve/message_router.h
  serve/msgpack_codec.h
  serve/policy_server.h
  serve/serve_handler.h
  serve/serve_dependencies.cmake
)
# The generated policy program's main (built only in generated projects); its --serve mode
# (policy_serve.cpp) joins it where the server's dependencies are found.
set(LOOPVLA_RUNTIME_PROGRAM_SOURCES
  policy_main.cpp
)
set(LOOPVLA_RUNTIME_PROGRAM_SERVE_SOURCES
  policy_serve.cpp
)
set(LOOPVLA_RUNTIME_HEADERS
  dtype.h
  error.h
  exec_context.h
  halting.h
  host_tensor.h
  kernels.h
  kernels/activation_fast.inc
  kernels/attention_fast.inc
  kernels/bf16_math.h
  kernels/fast_math.h
  kernels/gemm_bf16.inc
  kernels/gemm_driver.h
  kernels/gemm_f32.inc
  kernels/gemm_int8.inc
  kernels/internal.h
  kernels/isa_table.inc
  kernels/simd.h
  mapped_file.h
  packed_weights.h
  policy_api.h
  policy_instruction.h
  policy_model.h
  policy_serve.h
  positions.h
  thread_pool.h
  io/atomic_file.h
  io/byte_sink.h
  io/safetensors.h
  io/safetensors_writer.h
  io/tensor_io.h
  io/utf8.h
  preprocess/bicubic_antialias.h
  preprocess/image_file.h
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
  ${LOOPVLA_RUNTIME_PROGRAM_SOURCES} ${LOOPVLA_RUNTIME_HEADERS}
  ${LOOPVLA_RUNTIME_INSTRUCTION_SOURCES} ${LOOPVLA_RUNTIME_TOKENIZER_SOURCES} ${LOOPVLA_RUNTIME_TOKENIZER_HEADERS}
  ${LOOPVLA_RUNTIME_IMAGE_FILE_SOURCES} ${LOOPVLA_RUNTIME_SERVE_FILES} ${LOOPVLA_RUNTIME_PROGRAM_SERVE_SOURCES})
