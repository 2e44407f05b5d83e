# libFuzzer targets (clang only): cmake -DCMAKE_CXX_COMPILER=clang++ -DLOOPVLA_FUZZ=ON
add_executable(fuzz_safetensors fuzz_safetensors.cpp)
target_link_libraries(fuzz_safetensors PRIVATE loopvla_importer)
target_link_options(fuzz_safetensors PRIVATE -fsanitize=fuzzer)

add_executable(fuzz_graph_text fuzz_graph_text.cpp)
target_link_libraries(fuzz_graph_text PRIVATE loopvla_graph)
target_link_options(fuzz_graph_text PRIVATE -fsanitize=fuzzer)

add_executable(fuzz_tokenizer fuzz_tokenizer.cpp)
target_link_libraries(fuzz_tokenizer PRIVATE loopvla_tokenizer)
target_link_options(fuzz_tokenizer PRIVATE -fsanitize=fuzzer)

add_executable(fuzz_torch_archive fuzz_torch_archive.cpp)
target_link_libraries(fuzz_torch_archive PRIVATE loopvla_importer)
target_link_options(fuzz_torch_archive PRIVATE -fsanitize=fuzzer)
