# The one IR-aware part of the runtime side: executes a graph on the runtime kernels, and
# completes the inputs a user need not give.
add_library(loopvla_interpreter
  bf16_weights.cpp
  float_buffers.cpp
  interpreter.cpp
  kernel_params.cpp
  model_inputs.cpp
)
target_link_libraries(loopvla_interpreter PUBLIC loopvla_graph loopvla_runtime)
