add_library(loopvla_importer
  checkpoint.cpp
  head_weights.cpp
  model_file.cpp
  decoder_graph.cpp
  vision_graph.cpp
  hf_config.cpp
  json_file.cpp
  model_loader.cpp
  seeded_values.cpp
  starvla_checkpoint.cpp
  starvla_run.cpp
  tensor_store.cpp
  tensor_table.cpp
  torch_archive.cpp
  torch_pickle.cpp
  zip_archive.cpp
)
target_link_libraries(loopvla_importer PUBLIC loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime nlohmann_json::nlohmann_json)
target_link_libraries(loopvla_importer PRIVATE yaml-cpp)
