find_package(benchmark REQUIRED)

add_executable(bench_interpreter bench_interpreter.cpp)
target_link_libraries(bench_interpreter PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)

add_executable(bench_optimize bench_optimize.cpp)
target_link_libraries(bench_optimize PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)

# Eigen is only the baseline here: the runtime's own GEMM does not use it.
add_executable(bench_gemm bench_gemm.cpp legacy_linear.cpp)
target_link_libraries(bench_gemm PRIVATE loopvla_runtime Eigen3::Eigen)
# The baseline kernel is compiled as the runtime's ISA kernels are (runtime/CMakeLists.txt).
set_source_files_properties(legacy_linear.cpp PROPERTIES COMPILE_OPTIONS "${LOOPVLA_FAST_KERNEL_OPTIONS}")
if(LOOPVLA_NATIVE_KERNELS AND LOOPVLA_HAS_MARCH_NATIVE)
  # GCC 12 reports a false -Wmaybe-uninitialized inside its own AVX-512 intrinsics as Eigen uses them.
  target_compile_options(bench_gemm PRIVATE -march=native $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
endif()

# The loopvla runner of bench/peers.sh (the peers themselves are built or installed by the script).
add_executable(bench_peer_loopvla peers/loopvla_layer.cpp)
target_link_libraries(bench_peer_loopvla PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter loopvla_passes)

# The tokenizer on the real Qwen3 tokenizer.json (the test fixture).
add_executable(bench_tokenizer bench_tokenizer.cpp)
target_link_libraries(bench_tokenizer PRIVATE loopvla_tokenizer benchmark::benchmark)
target_compile_definitions(bench_tokenizer PRIVATE LOOPVLA_TOKENIZER_DIR="${PROJECT_SOURCE_DIR}/tests/data/tokenizer-qwen3")
# Camera frames to pixel_values (runtime/preprocess); OpenCV's resize only for scale.
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
add_executable(bench_preprocess bench_preprocess.cpp)
target_link_libraries(bench_preprocess PRIVATE loopvla_runtime ${OpenCV_LIBS})
target_include_directories(bench_preprocess SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
