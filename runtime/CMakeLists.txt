add_library(loopvla_runtime
  dtype.cpp
  halting.cpp
  host_tensor.cpp
  kernels_elementwise.cpp
  kernels_fast.cpp
  kernels_reference.cpp
  kernels_rope.cpp
  mapped_file.cpp
  positions.cpp
)
target_include_directories(loopvla_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_runtime PUBLIC Threads::Threads PRIVATE Eigen3::Eigen)

add_subdirectory(interpreter)
