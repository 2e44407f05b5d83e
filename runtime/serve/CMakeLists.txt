# The policy server (StarVLA's websocket + msgpack-numpy protocol), its own library so that only
# what serves links Boost and msgpack: the core libraries and the policy C API never do.
include(${CMAKE_CURRENT_SOURCE_DIR}/serve_dependencies.cmake)
list(TRANSFORM LOOPVLA_RUNTIME_SERVE_SOURCES PREPEND ${PROJECT_SOURCE_DIR}/runtime/ OUTPUT_VARIABLE serve_sources)
add_library(loopvla_serve ${serve_sources})
target_include_directories(loopvla_serve PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_serve PUBLIC loopvla_serve_deps nlohmann_json::nlohmann_json)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # GCC 12 under -fsanitize=address,undefined reports -Wmaybe-uninitialized inside Beast's HTTP
  # parser (boost::optional returned by value), a false positive at the inlined call site, which
  # the system-header exemption does not cover.
  set_source_files_properties(${PROJECT_SOURCE_DIR}/runtime/serve/policy_server.cpp
    PROPERTIES COMPILE_OPTIONS -Wno-maybe-uninitialized)
endif()
