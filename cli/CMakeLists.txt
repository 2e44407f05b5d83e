add_executable(loopvla
  main.cpp
  cmd_inspect.cpp
  cmd_synth.cpp
)
target_link_libraries(loopvla PRIVATE loopvla_importer CLI11::CLI11)
