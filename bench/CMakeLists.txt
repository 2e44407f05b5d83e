find_package(benchmark REQUIRED)

add_executable(bench_interpreter bench_interpreter.cpp)
target_link_libraries(bench_interpreter PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)
add_executable(bench_tower bench_tower.cpp)
target_link_libraries(bench_tower PRIVATE loopvla_importer loopvla_interpreter loopvla_passes)

add_executable(bench_optimize bench_optimize.cpp)
target_link_libraries(bench_optimize PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)

# The runtime's GEMMs on every ISA path the CPU has (the paths are compiled into loopvla_runtime).
add_executable(bench_gemm bench_gemm.cpp)
target_link_libraries(bench_gemm PRIVATE loopvla_runtime)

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
