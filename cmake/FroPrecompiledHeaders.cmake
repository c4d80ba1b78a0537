# Precompiled headers (FRO_PCH, GCC only): OpenCV's core, Eigen's core, nlohmann-json and, for the
# test suites, GoogleTest are parsed once per build instead of once per translation unit. Why: these
# four headers cost about 7 s of parsing in every translation unit that includes them, about half of
# a typical unit's 12-14 s (docs/RELIABILITY.md, "CI stages"). CLI11 and spdlog stay out: each
# keeps its own translation unit.
#
# A precompiled header is only valid for units compiled with the macros it was built with, so the
# targets are grouped by the three things that change those macros here: GoogleTest
# (GTEST_HAS_PTHREAD), OpenMP (-fopenmp defines _OPENMP, which Eigen and OpenCV test) and -pthread
# (_REENTRANT). Each group gets one donor target whose header the group's targets reuse
# (REUSE_FROM). -Winvalid-pch makes a unit that cannot use its header say so in the build log, and
# it then compiles as without one.
option(FRO_PCH "Precompile the heavy third-party headers once per build (GCC)" ON)

set(_fro_pch_common <algorithm> <cmath> <cstdint> <functional> <map> <memory> <mutex> <optional> <string> <vector>
  <Eigen/Core> <nlohmann/json.hpp> <opencv2/core.hpp>)

# The targets `target` links, following what passes compile flags on: its own LINK_LIBRARIES, then
# each dependency's INTERFACE_LINK_LIBRARIES ($<LINK_ONLY:...> entries pass none and are skipped).
function(_fro_compile_closure target out)
  get_target_property(_queue ${target} LINK_LIBRARIES)
  if(NOT _queue)
    set(_queue "")
  endif()
  set(_seen "")
  while(_queue)
    list(POP_FRONT _queue _t)
    if(_t MATCHES "^\\$<LINK_ONLY:" OR _t IN_LIST _seen)
      continue()
    endif()
    list(APPEND _seen ${_t})
    if(TARGET ${_t})
      get_target_property(_next ${_t} INTERFACE_LINK_LIBRARIES)
      if(_next)
        list(APPEND _queue ${_next})
      endif()
    endif()
  endwhile()
  set(${out} ${_seen} PARENT_SCOPE)
endfunction()

# Every C++ library and executable defined under `dir` (recursively).
function(_fro_targets_under dir out)
  get_property(_targets DIRECTORY ${dir} PROPERTY BUILDSYSTEM_TARGETS)
  get_property(_subdirs DIRECTORY ${dir} PROPERTY SUBDIRECTORIES)
  foreach(_sub IN LISTS _subdirs)
    _fro_targets_under(${_sub} _more)
    list(APPEND _targets ${_more})
  endforeach()
  set(${out} ${_targets} PARENT_SCOPE)
endfunction()

# Call once, after every target is defined.
function(fro_precompile_headers)
  if(NOT FRO_PCH OR NOT CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    return()
  endif()
  add_compile_options(-Winvalid-pch)
  get_target_property(_json_includes nlohmann_json::nlohmann_json INTERFACE_INCLUDE_DIRECTORIES)
  get_target_property(_eigen_includes Eigen3::Eigen INTERFACE_INCLUDE_DIRECTORIES)
  set(_fro_pch_includes ${OpenCV_INCLUDE_DIRS} ${_eigen_includes} ${_json_includes})
  if(TARGET GTest::gtest)
    get_target_property(_gtest_includes GTest::gtest INTERFACE_INCLUDE_DIRECTORIES)
    if(_gtest_includes)
      list(APPEND _fro_pch_includes ${_gtest_includes})
    endif()
  endif()
  _fro_targets_under(${PROJECT_SOURCE_DIR} _targets)
  foreach(_t IN LISTS _targets)
    get_target_property(_type ${_t} TYPE)
    if(NOT _type MATCHES "^(STATIC_LIBRARY|EXECUTABLE)$")
      continue()
    endif()
    get_target_property(_srcs ${_t} SOURCES)
    list(FILTER _srcs INCLUDE REGEX "\\.cpp$")
    if(NOT _srcs)
      continue()
    endif()
    _fro_compile_closure(${_t} _deps)
    set(_options "")
    foreach(_d IN LISTS _deps)
      if(TARGET ${_d})
        get_target_property(_o ${_d} INTERFACE_COMPILE_OPTIONS)
        if(_o)
          string(APPEND _options ";${_o}")
        endif()
      endif()
    endforeach()
    set(_key "")
    set(_libs "")
    if("GTest::gtest" IN_LIST _deps OR "GTest::GTest" IN_LIST _deps)
      string(APPEND _key "_gtest")
      list(APPEND _libs GTest::gtest)
    endif()
    if(_options MATCHES "-fopenmp")
      string(APPEND _key "_omp")
      list(APPEND _libs OpenMP::OpenMP_CXX)
    endif()
    # A pkg-config package's cflags (Aravis's glib) or Threads::Threads with the flag.
    set(_pthread OFF)
    if(_options MATCHES "-pthread")
      string(APPEND _key "_pthread")
      set(_pthread ON)
    endif()
    set(_donor fro_pch${_key})
    if(NOT TARGET ${_donor})
      add_library(${_donor} STATIC ${PROJECT_SOURCE_DIR}/cmake/pch_donor.cpp)
      target_link_libraries(${_donor} PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json ${OpenCV_LIBS} ${_libs})
      target_include_directories(${_donor} PRIVATE ${OpenCV_INCLUDE_DIRS})
      set(_headers ${_fro_pch_common})
      if(_libs MATCHES "GTest")
        list(APPEND _headers <gtest/gtest.h>)
      endif()
      target_precompile_headers(${_donor} PRIVATE ${_headers})
      if(_pthread)
        target_compile_options(${_donor} PRIVATE -pthread)
      endif()
    endif()
    target_precompile_headers(${_t} REUSE_FROM ${_donor})
    # The header falls back to including the real files where the compiler cannot use it, so every
    # target must find them.
    target_include_directories(${_t} SYSTEM PRIVATE ${_fro_pch_includes})
  endforeach()
endfunction()
