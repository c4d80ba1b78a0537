# Issue 11's reliability suite: the catalogue of bad inputs (docs/RELIABILITY.md) through the public
# APIs, and the crash-safety run (scripts/crash-safety.sh: frod killed with SIGKILL during
# calibration and streaming, then checked and restarted).
fro_test(reliability LIBS fro::rig fro::solver fro::optics fro::core ${OpenCV_LIBS})

# The short CI version of the crash-safety run: 10 rounds (about 2 minutes on an idle machine);
# `scripts/crash-safety.sh 100` is the full one. It needs bin/frod and bin/froctl; without them the
# script exits 77 and ctest reports the test skipped.
add_test(NAME reliability.crash_safety COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/crash-safety.sh 10)
set_tests_properties(reliability.crash_safety PROPERTIES LABELS "crash;reliability" TIMEOUT 600
  SKIP_RETURN_CODE 77 ENVIRONMENT "FRO_BIN_DIR=${PROJECT_BINARY_DIR}/bin")
if(TARGET frod AND TARGET froctl)
  add_dependencies(test_reliability frod froctl)
endif()
