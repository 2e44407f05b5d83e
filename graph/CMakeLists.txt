add_library(loopvla_graph
  builder.cpp
  constants.cpp
  ir.cpp
  parser.cpp
  printer.cpp
  type_rules.cpp
  verifier.cpp
)
target_link_libraries(loopvla_graph PUBLIC loopvla_runtime)
