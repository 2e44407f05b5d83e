# The one part of runtime/ that sees the IR: it maps graph ops to the kernels above.
add_library(loopvla_interpreter
  interpreter.cpp
)
target_link_libraries(loopvla_interpreter PUBLIC loopvla_graph loopvla_runtime)
