# Drawing with OpenCV core + imgproc; PNG encoding with libpng directly: OpenCV's imgcodecs would pull
# GDAL and ~130 more shared libraries into every loopvla process (0.1 s of start-up on each command).
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
find_package(PNG REQUIRED)
add_library(loopvla_verify
  compare.cpp
  plot.cpp
  stage.cpp
  verify.cpp
)
target_link_libraries(loopvla_verify PUBLIC loopvla_importer loopvla_interpreter loopvla_codegen PRIVATE ${OpenCV_LIBS} PNG::PNG)
target_include_directories(loopvla_verify SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
