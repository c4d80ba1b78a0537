# fro_module(NAME DEPS ...): one static library per module folder, from every .cpp in the folder and
# in its backend subfolders. A module with no sources yet is an INTERFACE library.
function(fro_module name)
  cmake_parse_arguments(ARG "" "" "DEPS;PRIVATE_DEPS;SUBDIRS" ${ARGN})
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  foreach(_sub IN LISTS ARG_SUBDIRS)
    file(GLOB _subsrcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${_sub}/*.cpp)
    list(APPEND _srcs ${_subsrcs})
  endforeach()
  if(_srcs)
    add_library(fro_${name} STATIC ${_srcs})
    target_include_directories(fro_${name} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(fro_${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  else()
    add_library(fro_${name} INTERFACE)
    target_include_directories(fro_${name} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(fro_${name} INTERFACE ${ARG_DEPS})
  endif()
  add_library(fro::${name} ALIAS fro_${name})
endfunction()

# fro_test(MODULE [LIBS ...]): one GoogleTest executable per tests/<module>/ folder.
function(fro_test module)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  add_executable(test_${module} ${_srcs})
  target_link_libraries(test_${module} PRIVATE ${ARG_LIBS} GTest::gtest GTest::gtest_main GTest::gmock)
  target_compile_definitions(test_${module} PRIVATE
    FRO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FRO_BINARY_DIR="${PROJECT_BINARY_DIR}")
  set_target_properties(test_${module} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  include(GoogleTest)
  gtest_discover_tests(test_${module} DISCOVERY_MODE PRE_TEST
    PROPERTIES LABELS ${module} ENVIRONMENT "FRO_BIN_DIR=${PROJECT_BINARY_DIR}/bin")
endfunction()
