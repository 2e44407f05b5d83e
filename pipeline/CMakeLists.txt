# The flows the CLI runs: convert, optimize, inspect, synth. Each composes the importer, the
# registered passes and the writers; the CLI only parses flags and calls these.
add_library(loopvla_pipeline
  convert.cpp
  inspect.cpp
  optimize.cpp
  synth.cpp
)
target_link_libraries(loopvla_pipeline PUBLIC loopvla_importer loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime nlohmann_json::nlohmann_json)
