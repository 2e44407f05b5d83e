add_library(loopvla_runtime
  dtype.cpp
  mapped_file.cpp
)
target_include_directories(loopvla_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_runtime PUBLIC Threads::Threads)
