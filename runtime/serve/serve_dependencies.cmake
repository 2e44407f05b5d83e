# What the policy server (runtime/serve) needs, found once and gathered in the interface target
# loopvla_serve_deps: Boost's headers (Asio and Beast; Boost.System is header-only since 1.69) and
# msgpack-cxx (header-only). loopvla includes this from runtime/serve/CMakeLists.txt; a generated
# project that serves includes the same file, so the robot's machine needs only the two Debian
# packages libboost-dev and libmsgpack-cxx-dev (Debian's libmsgpack-dev is the C library alone).
# In a generated project (runtime files under RUNTIME_DIR, sources.cmake included):
#   include(${RUNTIME_DIR}/serve/serve_dependencies.cmake)
#   list(TRANSFORM LOOPVLA_RUNTIME_SERVE_SOURCES PREPEND ${RUNTIME_DIR}/ OUTPUT_VARIABLE serve_sources)
#   add_library(loopvla_serve STATIC ${serve_sources})
#   target_include_directories(loopvla_serve PUBLIC <the folder above runtime/>)
#   target_link_libraries(loopvla_serve PUBLIC loopvla_serve_deps nlohmann_json::nlohmann_json)
#   target_link_libraries(policy PRIVATE loopvla_serve)
#
# LOOPVLA_SERVE_OPTIONAL ON (generated projects): nothing is required; LOOPVLA_SERVE_FOUND says
# whether the server can be built.
if(TARGET loopvla_serve_deps)
  set(LOOPVLA_SERVE_FOUND ON)
  return()
endif()
set(LOOPVLA_SERVE_FOUND OFF)

find_package(Threads REQUIRED)
if(LOOPVLA_SERVE_OPTIONAL)
  find_package(Boost 1.70 QUIET)
  if(NOT Boost_FOUND)
    return()
  endif()
else()
  find_package(Boost 1.70 REQUIRED)
endif()

# msgpack-cxx's CMake package is named "msgpack-cxx" from release 6 on and "msgpack" before
# (Debian 12's 4.1: target msgpackc-cxx); without either, the bare headers will do.
find_package(msgpack-cxx CONFIG QUIET)
if(TARGET msgpack-cxx)
  set(LOOPVLA_MSGPACK_TARGET msgpack-cxx)
else()
  find_package(msgpack CONFIG QUIET)
  if(TARGET msgpackc-cxx)
    set(LOOPVLA_MSGPACK_TARGET msgpackc-cxx)
  endif()
endif()

add_library(loopvla_serve_deps INTERFACE)
target_link_libraries(loopvla_serve_deps INTERFACE Boost::boost Threads::Threads)
if(LOOPVLA_MSGPACK_TARGET)
  target_link_libraries(loopvla_serve_deps INTERFACE ${LOOPVLA_MSGPACK_TARGET})
else()
  find_path(LOOPVLA_MSGPACK_INCLUDE_DIR msgpack.hpp)
  if(NOT LOOPVLA_MSGPACK_INCLUDE_DIR AND LOOPVLA_SERVE_OPTIONAL)
    return()
  elseif(NOT LOOPVLA_MSGPACK_INCLUDE_DIR)
    message(FATAL_ERROR "the policy server needs msgpack-cxx (Debian: apt install libmsgpack-cxx-dev)")
  endif()
  target_include_directories(loopvla_serve_deps SYSTEM INTERFACE ${LOOPVLA_MSGPACK_INCLUDE_DIR})
  target_compile_definitions(loopvla_serve_deps INTERFACE MSGPACK_DEFAULT_API_VERSION=3)
endif()
set(LOOPVLA_SERVE_FOUND ON)
