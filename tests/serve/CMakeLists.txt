# The policy server: its message logic in C++ (serve_test), its websocket side from Python with a
# client written like the authors' (python3-websockets, python3-msgpack), against the fake policy.
add_library(loopvla_fake_policy STATIC fake_policy.cpp)
target_link_libraries(loopvla_fake_policy PUBLIC loopvla_serve)

add_executable(serve_test serve_test.cpp)
target_link_libraries(serve_test PRIVATE loopvla_fake_policy GTest::gtest_main)
gtest_discover_tests(serve_test DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

add_executable(fake_policy_server fake_policy_server.cpp)
target_link_libraries(fake_policy_server PRIVATE loopvla_fake_policy CLI11::CLI11)

add_test(NAME Serve.PythonClient
  COMMAND ${LOOPVLA_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_policy_server.py
          --server $<TARGET_FILE:fake_policy_server>)
set_tests_properties(Serve.PythonClient PROPERTIES TIMEOUT 300)
