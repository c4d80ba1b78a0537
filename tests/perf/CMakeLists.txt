# tests/perf: the assembled-matrix baseline (solver/baseline/, built into fro::solver), the adaptive
# mode, presets and the numerical behaviour (float against double, run-to-run determinism).
fro_test(perf LIBS fro::solver fro::optics fro::core ${OpenCV_LIBS})
# Determinism runs the OpenMP solver with 1 and 2 threads: one extra ctest entry carries the
# "threads" label for the TSan stage (discovered tests get their names only at test time).
add_test(NAME perf_determinism_threads COMMAND test_perf --gtest_filter=Determinism.*)
set_tests_properties(perf_determinism_threads PROPERTIES LABELS "perf;threads")
