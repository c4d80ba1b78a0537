# solver/: scenes, targets, forward models (exact, fast), weights, SART and FISTA, FRO/RO/LFS/blend,
# metrics and contrast curves. Knows no hardware (docs/ARCHITECTURE.md); physics per optics.md.
# baseline/: the assembled Eigen sparse-matrix baseline (issue 4).
fro_module(solver DEPS fro::core fro::optics ${OpenCV_LIBS} OpenMP::OpenMP_CXX nlohmann_json::nlohmann_json
  SUBDIRS baseline)
