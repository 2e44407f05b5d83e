find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(loopvla_verify
  compare.cpp
  plot.cpp
  stage.cpp
  verify.cpp
)
target_link_libraries(loopvla_verify PUBLIC loopvla_importer loopvla_interpreter loopvla_codegen PRIVATE ${OpenCV_LIBS})
target_include_directories(loopvla_verify SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
