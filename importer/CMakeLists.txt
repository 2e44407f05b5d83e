add_library(loopvla_importer
  checkpoint.cpp
  convert.cpp
  head_weights.cpp
  model_file.cpp
  decoder_graph.cpp
  hf_config.cpp
  inspect.cpp
  json_file.cpp
  model_loader.cpp
  optimize.cpp
  seeded_values.cpp
  synth.cpp
  tensor_store.cpp
  tensor_table.cpp
)
target_link_libraries(loopvla_importer PUBLIC loopvla_interpreter loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime nlohmann_json::nlohmann_json)
