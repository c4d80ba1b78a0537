cmake_minimum_required(VERSION 3.25)
project(fro VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

include(cmake/FroOptions.cmake)
include(cmake/FroDependencies.cmake)
include(cmake/FroModule.cmake)
include(cmake/FroPrecompiledHeaders.cmake)

enable_testing()

# Module libraries, in dependency order (see docs/ARCHITECTURE.md).
add_subdirectory(core)
add_subdirectory(optics)
add_subdirectory(solver)
add_subdirectory(display)
add_subdirectory(capture)
add_subdirectory(firmware-host)
add_subdirectory(sim)
add_subdirectory(calib)
# rig/: assembles a rig from its config (backends by URI, sim included); used by tools and daemon.
if(EXISTS ${PROJECT_SOURCE_DIR}/rig/CMakeLists.txt)
  add_subdirectory(rig)
endif()
add_subdirectory(daemon)
add_subdirectory(tools)

if(FRO_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(FRO_BUILD_BENCHMARKS AND EXISTS ${PROJECT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
if(FRO_BUILD_FUZZERS AND EXISTS ${PROJECT_SOURCE_DIR}/fuzz/CMakeLists.txt)
  add_subdirectory(fuzz)
endif()

# After every target: each reuses the precompiled third-party headers of its group (FRO_PCH).
fro_precompile_headers()
