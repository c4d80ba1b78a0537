# Unit suites of display/ (gamma, alignment warp, patterns, URIs, file backend, panel group): no X.
fro_test(display LIBS fro::display)

# The x11 suite runs under its own X server: one wide screen holding both panels side by side
# (docs/DISPLAY.md). Without xvfb-run the binary runs bare and its tests skip, saying why.
file(GLOB _x11_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/x11/*.cpp)
add_executable(test_display_x11 ${_x11_test_srcs})
target_link_libraries(test_display_x11 PRIVATE fro::display GTest::gtest GTest::gtest_main)
set_target_properties(test_display_x11 PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
find_program(FRO_XVFB_RUN xvfb-run)
if(FRO_XVFB_RUN)
  add_test(NAME display_x11 COMMAND ${FRO_XVFB_RUN} -a -s "-screen 0 1400x350x24" $<TARGET_FILE:test_display_x11>)
else()
  add_test(NAME display_x11 COMMAND test_display_x11)
endif()
# Skipped tests print "[  SKIPPED ]"; ctest reports them as skipped rather than passed.
set_tests_properties(display_x11 PROPERTIES LABELS "display;x11" SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]" TIMEOUT 120)
# Under ASan, Qt's and X's never-freed process-lifetime allocations are suppressed (third-party only).
set_property(TEST display_x11 PROPERTY ENVIRONMENT "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/x11/lsan.supp")
