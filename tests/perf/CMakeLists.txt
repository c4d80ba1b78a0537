# tests/perf: the assembled-matrix baseline (solver/baseline/, built into fro::solver), the adaptive
# mode, presets and the numerical behaviour (float against double, run-to-run determinism).
fro_test(perf LIBS fro::solver fro::optics fro::core ${OpenCV_LIBS})
