# capture tests. Three executables, because each needs a different stand-in:
#   test_capture        decoding, frame arithmetic, and Aravis's in-process fake camera (gtest-discovered)
#   test_capture_gige   GigE Vision over loopback: starts arv-fake-gv-camera-0.8 on 127.0.0.1:3956,
#                       which only one process at a time can hold (RESOURCE_LOCK)
#   test_capture_v4l2   the V4L2 backend against a /dev/video0 emulated by umockdev, so it runs under
#                       umockdev-wrapper with a private TMPDIR
fro_test(capture LIBS fro::capture)

add_executable(test_capture_gige ${CMAKE_CURRENT_SOURCE_DIR}/gige/gige_loopback_test.cpp)
target_link_libraries(test_capture_gige PRIVATE fro::capture GTest::gtest GTest::gtest_main)
target_include_directories(test_capture_gige PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
set_target_properties(test_capture_gige PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
add_test(NAME capture_gige_loopback COMMAND test_capture_gige)
set_tests_properties(capture_gige_loopback PROPERTIES LABELS "capture" TIMEOUT 300
  RESOURCE_LOCK aravis_gige_loopback_127.0.0.1)

add_executable(test_capture_v4l2 ${CMAKE_CURRENT_SOURCE_DIR}/v4l2/v4l2_umockdev_test.cpp)
target_link_libraries(test_capture_v4l2 PRIVATE fro::capture PkgConfig::UMOCKDEV GTest::gtest GTest::gtest_main)
set_target_properties(test_capture_v4l2 PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
# ASan insists on coming first among preloaded libraries; umockdev's preload library must, so the
# check is relaxed (appended to whatever ASAN_OPTIONS the stage sets).
set(_umockdev_tmp ${CMAKE_CURRENT_BINARY_DIR}/umockdev-tmp)
add_test(NAME capture_v4l2_umockdev
  COMMAND sh -c "mkdir -p '${_umockdev_tmp}' && export TMPDIR='${_umockdev_tmp}' ASAN_OPTIONS=\"\${ASAN_OPTIONS:+\$ASAN_OPTIONS:}verify_asan_link_order=0\" && if command -v umockdev-wrapper >/dev/null; then exec umockdev-wrapper \"$0\"; else exec \"$0\"; fi"
          $<TARGET_FILE:test_capture_v4l2>)
# umockdev answers ioctls on its own thread; not labelled "threads" yet: not run under TSan so far.
set_tests_properties(capture_v4l2_umockdev PROPERTIES LABELS "capture" TIMEOUT 120)
