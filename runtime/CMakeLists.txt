add_library(loopvla_runtime
  dtype.cpp
  halting.cpp
  host_tensor.cpp
  kernels_elementwise.cpp
  kernels_fast.cpp
  kernels_reference.cpp
  kernels_rope.cpp
  kernels_rows.cpp
  mapped_file.cpp
  positions.cpp
)
target_include_directories(loopvla_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_runtime PUBLIC Threads::Threads)

# Only kernels_fast.cpp is compiled for the build machine's ISA (AVX2/FMA, AVX-512 where present),
# so wider instructions cannot leak into the rest of the program through shared inline or template
# instances. Builds happen on the machine that runs them (scripts/build.sh);
# turn this off to build a binary for another CPU.
if(LOOPVLA_NATIVE_KERNELS)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native LOOPVLA_HAS_MARCH_NATIVE)
  if(LOOPVLA_HAS_MARCH_NATIVE)
    set(native_options -march=native)
    if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
      # GCC 12 reports false -Wmaybe-uninitialized warnings on wide vector code.
      list(APPEND native_options -Wno-maybe-uninitialized)
    endif()
    set_source_files_properties(kernels_fast.cpp PROPERTIES COMPILE_OPTIONS "${native_options}")
  endif()
endif()

add_subdirectory(interpreter)
