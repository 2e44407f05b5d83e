# The runtime sources every generated project compiles (runtime/sources.cmake), embedded into
# loopvla at build time.
set(LOOPVLA_EMBEDDED_RUNTIME "")
foreach(relative ${LOOPVLA_RUNTIME_ALL_FILES})
  list(APPEND LOOPVLA_EMBEDDED_RUNTIME runtime/${relative})
endforeach()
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
  dimension_names.cpp
  emit_model.cpp
  frame_input.cpp
  instruction_source.cpp
  project.cpp
  weights_layout.cpp
  ${CMAKE_CURRENT_BINARY_DIR}/embedded_runtime.cpp
)
target_link_libraries(loopvla_codegen PUBLIC loopvla_interpreter loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime)
string(REPLACE ";" " " kernel_options "${LOOPVLA_KERNEL_OPTIONS}")
string(REPLACE ";" " " fast_kernel_options "${LOOPVLA_FAST_KERNEL_OPTIONS}")
target_compile_definitions(loopvla_codegen PRIVATE
  LOOPVLA_KERNEL_OPTIONS="${kernel_options}"
  LOOPVLA_FAST_KERNEL_OPTIONS="${fast_kernel_options}"
  LOOPVLA_CXX_COMPILER="${CMAKE_CXX_COMPILER}")
