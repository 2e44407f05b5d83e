find_package(GTest REQUIRED)
include(GoogleTest)

add_library(loopvla_test_util STATIC test_util.cpp)
target_link_libraries(loopvla_test_util PUBLIC loopvla_pipeline loopvla_importer loopvla_passes loopvla_interpreter GTest::gtest)
target_compile_definitions(loopvla_test_util PUBLIC
  LOOPVLA_TEST_DATA="${CMAKE_CURRENT_SOURCE_DIR}/data"
  LOOPVLA_CLI="$<TARGET_FILE:loopvla>")

# One executable per area keeps rebuilds small; all run under CTest.
function(loopvla_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE loopvla_test_util GTest::gtest_main)
  add_dependencies(${name} loopvla)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

loopvla_test(dtype_test dtype_test.cpp)
loopvla_test(safetensors_test safetensors_test.cpp safetensors_writer_test.cpp)
loopvla_test(torch_archive_test torch_archive_test.cpp)
loopvla_test(importer_test hf_config_test.cpp checkpoint_test.cpp fixtures_test.cpp synth_test.cpp)
loopvla_test(cli_test cli_test.cpp logits_test.cpp)
loopvla_test(graph_test graph_test.cpp positions_test.cpp ops_test.cpp fusion_test.cpp)
loopvla_test(kernels_test kernels_test.cpp kernels_threaded_test.cpp kernels_int8_test.cpp kernels_isa_test.cpp halting_test.cpp)
loopvla_test(convert_test convert_test.cpp)
loopvla_test(verify_test verify_test.cpp)
loopvla_test(optimize_test optimize_test.cpp)
loopvla_test(precision_test precision_test.cpp)
# The tokenizer: Hugging Face's recorded ids, and properties checked against ICU (independent of
# the utf8proc and PCRE2 tables the tokenizer itself uses).
find_package(ICU REQUIRED COMPONENTS uc)
loopvla_test(tokenizer_test tokenizer_test.cpp tokenizer_property_test.cpp tokenizer_prompt_test.cpp tokenizer_test_util.cpp)
target_link_libraries(tokenizer_test PRIVATE loopvla_tokenizer ICU::uc)
loopvla_test(vision_test vision_test.cpp)
loopvla_test(preprocess_test preprocess_test.cpp)
find_package(PNG REQUIRED)
find_package(JPEG REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc)
target_link_libraries(preprocess_test PRIVATE PNG::PNG JPEG::JPEG ${OpenCV_LIBS})
target_include_directories(preprocess_test SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(verify_test PRIVATE loopvla_verify)
# The C API every generated runtime shares, compiled against a hand-written model (policy_api/).
loopvla_test(policy_api_test policy_api_test.cpp ${LOOPVLA_RUNTIME_MODEL_API_SOURCES})
target_include_directories(policy_api_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/policy_api)

# Independent float64 reference (Debian's python3 + numpy, installed by scripts/setup.sh).
find_program(LOOPVLA_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
add_test(NAME Reference.DecoderMatchesFloat64
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_decoder.py
          --loopvla $<TARGET_FILE:loopvla> --work ${CMAKE_CURRENT_BINARY_DIR}/reference-work)
set_tests_properties(Reference.DecoderMatchesFloat64 PROPERTIES TIMEOUT 600)
add_test(NAME Reference.LoopVlaMatchesPyTorch
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_loopvla.py
          --loopvla $<TARGET_FILE:loopvla> --work ${CMAKE_CURRENT_BINARY_DIR}/loopvla-reference-work)
set_tests_properties(Reference.LoopVlaMatchesPyTorch PROPERTIES TIMEOUT 600)
add_test(NAME Reference.VisionMatchesPyTorch
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_vision.py
          --loopvla $<TARGET_FILE:loopvla> --work ${CMAKE_CURRENT_BINARY_DIR}/vision-reference-work)
set_tests_properties(Reference.VisionMatchesPyTorch PROPERTIES TIMEOUT 600)
add_test(NAME Reference.PreprocessMatchesPyTorch
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_preprocess.py
          --loopvla $<TARGET_FILE:loopvla> --work ${CMAKE_CURRENT_BINARY_DIR}/preprocess-reference-work)
set_tests_properties(Reference.PreprocessMatchesPyTorch PROPERTIES TIMEOUT 600)
# StarVLA LoopOFT: the reference's own invariants, then loopvla's conversion and run against it.
add_test(NAME Reference.StarvlaReferenceSelfCheck
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_starvla.py --work ${CMAKE_CURRENT_BINARY_DIR}/starvla-self-work)
set_tests_properties(Reference.StarvlaReferenceSelfCheck PROPERTIES TIMEOUT 600)
add_test(NAME Reference.StarvlaRunsMatchPyTorch
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/reference/check_starvla_loopvla.py
          --loopvla $<TARGET_FILE:loopvla> --work ${CMAKE_CURRENT_BINARY_DIR}/starvla-reference-work)
set_tests_properties(Reference.StarvlaRunsMatchPyTorch PROPERTIES TIMEOUT 600)

# The policy server (runtime/serve): C++ message tests and Python websocket client tests.
add_subdirectory(serve)

# Generated runtimes: built once by a fixture (tests/codegen/build_projects.sh), then checked.
set(LOOPVLA_CODEGEN_WORK ${CMAKE_CURRENT_BINARY_DIR}/codegen-work)
add_test(NAME Codegen.BuildProjects
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/codegen/build_projects.sh $<TARGET_FILE:loopvla> ${CMAKE_CXX_COMPILER} ${LOOPVLA_CODEGEN_WORK} ${CMAKE_CURRENT_SOURCE_DIR}/data)
set_tests_properties(Codegen.BuildProjects PROPERTIES TIMEOUT 900 FIXTURES_SETUP codegen_projects)
add_executable(codegen_test codegen_test.cpp)
target_link_libraries(codegen_test PRIVATE loopvla_test_util GTest::gtest_main)
target_compile_definitions(codegen_test PRIVATE LOOPVLA_CODEGEN_WORK="${LOOPVLA_CODEGEN_WORK}")
add_dependencies(codegen_test loopvla)
gtest_discover_tests(codegen_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED codegen_projects)
add_executable(codegen_layout_test codegen_layout_test.cpp)
target_link_libraries(codegen_layout_test PRIVATE loopvla_codegen loopvla_test_util GTest::gtest_main)
target_compile_definitions(codegen_layout_test PRIVATE LOOPVLA_CODEGEN_WORK="${LOOPVLA_CODEGEN_WORK}")
add_dependencies(codegen_layout_test loopvla)
gtest_discover_tests(codegen_layout_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED codegen_projects)
add_executable(codegen_vision_test codegen_vision_test.cpp)
target_link_libraries(codegen_vision_test PRIVATE loopvla_test_util GTest::gtest_main)
target_compile_definitions(codegen_vision_test PRIVATE LOOPVLA_CODEGEN_WORK="${LOOPVLA_CODEGEN_WORK}")
add_dependencies(codegen_vision_test loopvla)
gtest_discover_tests(codegen_vision_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED codegen_projects)
add_executable(codegen_starvla_test codegen_starvla_test.cpp)
target_link_libraries(codegen_starvla_test PRIVATE loopvla_test_util GTest::gtest_main)
target_compile_definitions(codegen_starvla_test PRIVATE LOOPVLA_CODEGEN_WORK="${LOOPVLA_CODEGEN_WORK}" LOOPVLA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(codegen_starvla_test loopvla)
gtest_discover_tests(codegen_starvla_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600 FIXTURES_REQUIRED codegen_projects)
