find_package(GTest REQUIRED)
include(GoogleTest)

add_library(loopvla_test_util STATIC test_util.cpp)
target_link_libraries(loopvla_test_util PUBLIC loopvla_importer GTest::gtest)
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
loopvla_test(importer_test hf_config_test.cpp checkpoint_test.cpp fixtures_test.cpp synth_test.cpp)
loopvla_test(cli_test cli_test.cpp)
