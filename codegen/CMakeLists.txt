# The runtime sources every generated project compiles, embedded into loopvla at build time.
set(LOOPVLA_EMBEDDED_RUNTIME
  runtime/dtype.cpp runtime/dtype.h runtime/error.h runtime/halting.cpp runtime/halting.h
  runtime/host_tensor.cpp runtime/host_tensor.h runtime/kernels.h runtime/kernels_impl.h
  runtime/kernels_elementwise.cpp runtime/kernels_fast.cpp runtime/kernels_reference.cpp runtime/kernels_rope.cpp
  runtime/kernels_rows.cpp runtime/mapped_file.cpp runtime/mapped_file.h runtime/packed_weights.cpp
  runtime/packed_weights.h runtime/policy_main.cpp runtime/positions.cpp runtime/positions.h
  runtime/io/atomic_file.cpp runtime/io/atomic_file.h runtime/io/byte_sink.h runtime/io/safetensors.cpp runtime/io/safetensors.h
  runtime/io/safetensors_writer.cpp runtime/io/safetensors_writer.h runtime/io/tensor_io.cpp runtime/io/tensor_io.h
  runtime/io/utf8.cpp runtime/io/utf8.h
)
set(embedded_dependencies ${CMAKE_CURRENT_SOURCE_DIR}/embed_sources.cmake)
foreach(relative ${LOOPVLA_EMBEDDED_RUNTIME})
  list(APPEND embedded_dependencies ${PROJECT_SOURCE_DIR}/${relative})
endforeach()
string(REPLACE ";" "|" embedded_argument "${LOOPVLA_EMBEDDED_RUNTIME}")
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/embedded_runtime.cpp
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -DFILES=${embedded_argument}
          -DOUTPUT=${CMAKE_CURRENT_BINARY_DIR}/embedded_runtime.cpp -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_sources.cmake
  DEPENDS ${embedded_dependencies}
  COMMENT "Embedding the runtime sources for generated projects"
  VERBATIM)

add_library(loopvla_codegen
  emit_model.cpp
  project.cpp
  weights_layout.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/embedded_runtime.cpp
)
target_link_libraries(loopvla_codegen PUBLIC loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime)
string(REPLACE ";" " " kernel_options "${LOOPVLA_KERNEL_OPTIONS}")
string(REPLACE ";" " " fast_kernel_options "${LOOPVLA_FAST_KERNEL_OPTIONS}")
target_compile_definitions(loopvla_codegen PRIVATE
  LOOPVLA_KERNEL_OPTIONS="${kernel_options}"
  LOOPVLA_FAST_KERNEL_OPTIONS="${fast_kernel_options}"
  LOOPVLA_CXX_COMPILER="${CMAKE_CXX_COMPILER}")
