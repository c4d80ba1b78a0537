# Tests of firmware-host/ and of the simulated firmware in sim/firmware/.
# sim/firmware's sources are compiled in directly (not through fro::sim), so this suite builds and
# runs on its own while the rest of sim/ changes.
file(GLOB _fro_sim_firmware_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/sim/firmware/*.cpp)

fro_test(firmware_host LIBS fro::firmware_host fro::core)
target_sources(test_firmware_host PRIVATE ${_fro_sim_firmware_srcs})

# The real libusb path against a umockdev-emulated device (../shared/design/stand-ins.md): the
# binary runs under umockdev-wrapper with a private TMPDIR. Its tests GTEST_SKIP outside it.
add_executable(test_firmware_host_usb ${CMAKE_CURRENT_SOURCE_DIR}/umockdev/usb_umockdev_test.cpp ${_fro_sim_firmware_srcs})
target_link_libraries(test_firmware_host_usb PRIVATE fro::firmware_host fro::core GTest::gtest GTest::gtest_main)
set_target_properties(test_firmware_host_usb PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
# Under TSan, races inside umockdev, libudev and glib (uninstrumented, not ours) are suppressed by
# umockdev/tsan.supp.
fro_umockdev_test(NAME firmware_host.usb_umockdev TARGET test_firmware_host_usb LABELS firmware_host umockdev
  WRAPPED_LABELS threads ENVIRONMENT "TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/umockdev/tsan.supp")
