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

# fro_umockdev_test(NAME n TARGET t LABELS ... [WRAPPED_LABELS ...] [ENVIRONMENT ...]): runs test
# executable t under umockdev-wrapper with a private TMPDIR (../shared/design/stand-ins.md).
# umockdev-wrapper preloads its library ahead of the ASan runtime, so ASan is told the order is
# fine. WRAPPED_LABELS and ENVIRONMENT apply only under the wrapper. Without the wrapper the binary
# runs plainly, so that its tests report SKIPPED with the reason rather than vanish.
function(fro_umockdev_test)
  cmake_parse_arguments(ARG "" "NAME;TARGET" "LABELS;WRAPPED_LABELS;ENVIRONMENT" ${ARGN})
  find_program(FRO_UMOCKDEV_WRAPPER umockdev-wrapper)
  if(FRO_UMOCKDEV_WRAPPER)
    set(_tmp ${CMAKE_CURRENT_BINARY_DIR}/umockdev-tmp)
    file(MAKE_DIRECTORY ${_tmp})
    add_test(NAME ${ARG_NAME} COMMAND ${FRO_UMOCKDEV_WRAPPER} $<TARGET_FILE:${ARG_TARGET}>)
    set(_env "TMPDIR=${_tmp}" "ASAN_OPTIONS=verify_asan_link_order=0" ${ARG_ENVIRONMENT})
    set(_labels ${ARG_LABELS} ${ARG_WRAPPED_LABELS})
    set_tests_properties(${ARG_NAME} PROPERTIES ENVIRONMENT "${_env}" LABELS "${_labels}" TIMEOUT 120)
  else()
    add_test(NAME ${ARG_NAME} COMMAND ${ARG_TARGET})
    set_tests_properties(${ARG_NAME} PROPERTIES LABELS "${ARG_LABELS}" SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")
  endif()
endfunction()
