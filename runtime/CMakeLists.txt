# The runtime: kernels and halting logic (what generated runtimes link), plus the file readers
# both sides share. LOOPVLA_KERNEL_SOURCES is also the list codegen copies into generated projects.
set(LOOPVLA_KERNEL_SOURCES
  kernels_elementwise.cpp
  kernels_fast.cpp
  kernels_reference.cpp
  kernels_rope.cpp
  kernels_rows.cpp
)
add_library(loopvla_runtime
  ${LOOPVLA_KERNEL_SOURCES}
  dtype.cpp
  halting.cpp
  host_tensor.cpp
  mapped_file.cpp
  packed_weights.cpp
  positions.cpp
)
target_include_directories(loopvla_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_runtime PUBLIC Threads::Threads)

# Kernel arithmetic must not depend on the build type: generated runtimes compile these same files
# with these same options (codegen/project.cpp), and the interpreter and the generated binary must
# agree bit for bit. -O3 and explicit contraction fix where fused multiply-adds appear.
set(LOOPVLA_KERNEL_OPTIONS -O3 -ffp-contract=fast)
set(LOOPVLA_FAST_KERNEL_OPTIONS ${LOOPVLA_KERNEL_OPTIONS})

# Only kernels_fast.cpp is compiled for the build machine's ISA (AVX2/FMA, AVX-512 where present),
# so wider instructions cannot leak into the rest of the program through shared inline or template
# instances. Builds happen on the machine that runs them (scripts/build.sh); turn this off to build
# a binary for another CPU.
if(LOOPVLA_NATIVE_KERNELS)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native LOOPVLA_HAS_MARCH_NATIVE)
  if(LOOPVLA_HAS_MARCH_NATIVE)
    list(APPEND LOOPVLA_FAST_KERNEL_OPTIONS -march=native)
  endif()
endif()
foreach(source ${LOOPVLA_KERNEL_SOURCES})
  if(source STREQUAL "kernels_fast.cpp")
    set_source_files_properties(${source} PROPERTIES COMPILE_OPTIONS "${LOOPVLA_FAST_KERNEL_OPTIONS}")
  else()
    set_source_files_properties(${source} PROPERTIES COMPILE_OPTIONS "${LOOPVLA_KERNEL_OPTIONS}")
  endif()
endforeach()
set(LOOPVLA_KERNEL_OPTIONS "${LOOPVLA_KERNEL_OPTIONS}" PARENT_SCOPE)
set(LOOPVLA_FAST_KERNEL_OPTIONS "${LOOPVLA_FAST_KERNEL_OPTIONS}" PARENT_SCOPE)

add_subdirectory(io)
add_subdirectory(interpreter)
