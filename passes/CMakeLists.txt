add_library(loopvla_passes
  dce.cpp
  pass_manager.cpp
)
target_link_libraries(loopvla_passes PUBLIC loopvla_graph)
