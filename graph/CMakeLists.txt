add_library(loopvla_graph
  builder.cpp
  constants.cpp
  ops.cpp
  ir.cpp
  parser.cpp
  printer.cpp
  rewrite.cpp
  type_rules.cpp
  verifier.cpp
)
target_link_libraries(loopvla_graph PUBLIC loopvla_runtime)
