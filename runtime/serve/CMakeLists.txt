# The policy server (StarVLA's websocket + msgpack-numpy protocol), its own library so that only
# what serves links Boost and msgpack: the core libraries and the policy C API never do.
include(${CMAKE_CURRENT_SOURCE_DIR}/serve_dependencies.cmake)
list(TRANSFORM LOOPVLA_RUNTIME_SERVE_SOURCES PREPEND ${PROJECT_SOURCE_DIR}/runtime/ OUTPUT_VARIABLE serve_sources)
add_library(loopvla_serve ${serve_sources})
target_include_directories(loopvla_serve PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(loopvla_serve PUBLIC loopvla_serve_deps nlohmann_json::nlohmann_json)
