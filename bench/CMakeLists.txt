find_package(benchmark REQUIRED)

add_executable(bench_interpreter bench_interpreter.cpp)
target_link_libraries(bench_interpreter PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)

add_executable(bench_optimize bench_optimize.cpp)
target_link_libraries(bench_optimize PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter benchmark::benchmark)

# The runtime's GEMMs on every ISA path the CPU has (the paths are compiled into loopvla_runtime).
add_executable(bench_gemm bench_gemm.cpp)
target_link_libraries(bench_gemm PRIVATE loopvla_runtime)

# The loopvla runner of bench/peers.sh (the peers themselves are built or installed by the script).
add_executable(bench_peer_loopvla peers/loopvla_layer.cpp)
target_link_libraries(bench_peer_loopvla PRIVATE loopvla_pipeline loopvla_importer loopvla_interpreter loopvla_passes)
