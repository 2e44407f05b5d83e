add_library(loopvla_importer
  atomic_file.cpp
  checkpoint.cpp
  decoder_graph.cpp
  hf_config.cpp
  inspect.cpp
  json_file.cpp
  model_loader.cpp
  tensor_io.cpp
  safetensors.cpp
  safetensors_writer.cpp
  synth.cpp
  tensor_store.cpp
  tensor_table.cpp
  utf8.cpp
)
target_link_libraries(loopvla_importer PUBLIC loopvla_graph loopvla_runtime nlohmann_json::nlohmann_json)
