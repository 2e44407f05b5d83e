# The runtime: exactly what a generated project compiles (runtime/sources.cmake lists it). Kernels,
# halting, packed weights and host tensors in loopvla_runtime; file I/O in loopvla_runtime_io.
include(${CMAKE_CURRENT_SOURCE_DIR}/sources.cmake)

add_library(loopvla_runtime
  ${LOOPVLA_RUNTIME_KERNELS}
  ${LOOPVLA_RUNTIME_POLICY_SOURCES}
  ${LOOPVLA_RUNTIME_HOST_SOURCES}
  ${LOOPVLA_RUNTIME_PREPROCESS_SOURCES}
)
target_include_directories(loopvla_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_runtime PUBLIC Threads::Threads)

add_library(loopvla_runtime_io ${LOOPVLA_RUNTIME_IO_SOURCES})
target_link_libraries(loopvla_runtime_io PUBLIC loopvla_runtime nlohmann_json::nlohmann_json)

# The tokenizer: PCRE2 runs the split regex, utf8proc does NFC (scripts/setup.sh installs both).
find_package(PkgConfig REQUIRED)
pkg_check_modules(LOOPVLA_PCRE2 REQUIRED IMPORTED_TARGET libpcre2-8)
pkg_check_modules(LOOPVLA_UTF8PROC REQUIRED IMPORTED_TARGET libutf8proc)
add_library(loopvla_tokenizer ${LOOPVLA_RUNTIME_TOKENIZER_SOURCES})
target_link_libraries(loopvla_tokenizer PUBLIC loopvla_runtime_io PRIVATE PkgConfig::LOOPVLA_PCRE2 PkgConfig::LOOPVLA_UTF8PROC)

# Kernel arithmetic must not depend on the build type: generated runtimes compile these same files
# with these same options (codegen/project.cpp), and the interpreter and the generated binary must
# agree bit for bit. -O3 and explicit contraction fix where fused multiply-adds appear.
set(LOOPVLA_KERNEL_OPTIONS -O3 -ffp-contract=fast)
set(LOOPVLA_FAST_KERNEL_OPTIONS ${LOOPVLA_KERNEL_OPTIONS})

# Only the ISA kernels are compiled for the build machine's ISA (AVX2/FMA, AVX-512 where present),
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
set_source_files_properties(${LOOPVLA_RUNTIME_PORTABLE_KERNELS} PROPERTIES COMPILE_OPTIONS "${LOOPVLA_KERNEL_OPTIONS}")
set_source_files_properties(${LOOPVLA_RUNTIME_ISA_KERNELS} PROPERTIES COMPILE_OPTIONS "${LOOPVLA_FAST_KERNEL_OPTIONS}")
set(LOOPVLA_KERNEL_OPTIONS "${LOOPVLA_KERNEL_OPTIONS}" PARENT_SCOPE)
set(LOOPVLA_FAST_KERNEL_OPTIONS "${LOOPVLA_FAST_KERNEL_OPTIONS}" PARENT_SCOPE)
set(LOOPVLA_RUNTIME_ALL_FILES "${LOOPVLA_RUNTIME_ALL_FILES}" PARENT_SCOPE)
# The C API is compiled against a model's policy.h: tests/ builds it against a hand-written one.
list(TRANSFORM LOOPVLA_RUNTIME_MODEL_API_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
set(LOOPVLA_RUNTIME_MODEL_API_SOURCES "${LOOPVLA_RUNTIME_MODEL_API_SOURCES}" PARENT_SCOPE)
