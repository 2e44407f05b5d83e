# Safetensors files without trusting them (reader, validating every field), atomic writes, and the
# run/verify tensor files. Shared by the toolchain and by the command-line program of generated
# runtimes (codegen copies these sources into its projects).
add_library(loopvla_runtime_io
  atomic_file.cpp
  safetensors.cpp
  safetensors_writer.cpp
  tensor_io.cpp
  utf8.cpp
)
target_link_libraries(loopvla_runtime_io PUBLIC loopvla_runtime nlohmann_json::nlohmann_json)
