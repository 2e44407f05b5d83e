# The flows the CLI runs: convert, optimize, inspect, synth. Each composes the importer, the
# registered passes and the writers; the CLI only parses flags and calls these.
add_library(loopvla_pipeline
  client_resize.cpp
  convert.cpp
  ${PROJECT_SOURCE_DIR}/runtime/preprocess/image_file.cpp  # the generated runtime's own, one decoder for both
  inspect.cpp
  optimize.cpp
  policy_prompt.cpp
  preprocess.cpp
  synth.cpp
)
target_link_libraries(loopvla_pipeline PUBLIC loopvla_importer loopvla_passes loopvla_graph loopvla_runtime_io loopvla_runtime loopvla_tokenizer nlohmann_json::nlohmann_json)
# Image files: libpng and libjpeg-turbo directly; the client-side resize: OpenCV imgproc only
# (imgcodecs would load GDAL and ~130 shared libraries into every loopvla command).
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
target_link_libraries(loopvla_pipeline PRIVATE PNG::PNG JPEG::JPEG ${OpenCV_LIBS})
target_include_directories(loopvla_pipeline SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
