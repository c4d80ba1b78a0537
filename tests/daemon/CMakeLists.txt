# The daemon suite: protocol, server, state machine, jobs, streaming pipeline and controller, and
# frod itself (started as a process on the simulated rig). Every test here runs threads (the
# server's I/O loop, jobs, the pipeline's stages), so the suite carries the "threads" label for the
# TSan stage; fro_test() cannot add a label, hence the explicit target (gtest_discover_tests
# splits a label list into separate properties, so the one label is "threads"; select the suite
# with -R or by its executable).
file(GLOB _daemon_test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(test_daemon ${_daemon_test_srcs})
target_link_libraries(test_daemon PRIVATE fro::daemon fro::rig GTest::gtest GTest::gtest_main GTest::gmock)
target_compile_definitions(test_daemon PRIVATE FRO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FRO_BINARY_DIR="${PROJECT_BINARY_DIR}")
set_target_properties(test_daemon PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
# The process tests start bin/frod and run bin/froctl.
add_dependencies(test_daemon frod froctl)
include(GoogleTest)
gtest_discover_tests(test_daemon DISCOVERY_MODE PRE_TEST
  PROPERTIES LABELS threads ENVIRONMENT "FRO_BIN_DIR=${PROJECT_BINARY_DIR}/bin")

# frod's controller with the stage on the REAL libusb path against a umockdev-emulated device
# (firmware-host/usb/umockdev_device.h): the USB device vanishes and returns. The binary runs under
# umockdev-wrapper with a private TMPDIR; outside it its test skips. Not labelled "threads": umockdev
# and glib are uninstrumented, and it has not been run under TSan.
add_executable(test_daemon_usb ${CMAKE_CURRENT_SOURCE_DIR}/umockdev/frod_usb_stage_test.cpp)
target_link_libraries(test_daemon_usb PRIVATE fro::daemon fro::rig fro::firmware_host fro::sim GTest::gtest GTest::gtest_main)
set_target_properties(test_daemon_usb PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
fro_umockdev_test(NAME daemon.usb_umockdev TARGET test_daemon_usb LABELS daemon umockdev)
