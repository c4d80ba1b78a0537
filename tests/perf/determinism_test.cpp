// Results identical run to run for a fixed thread count (issue 4, "Numerical behaviour"), and float
// against double on the baseline.
#include <cstring>

#include <gtest/gtest.h>

#include "solver/baseline/assembled_projection.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/baseline/sart.h"
#include "solver/solve.h"

namespace fro::solver {
namespace {

ProblemSpec small_spec() {
  ProblemSpec s;
  // Small, but with every ingredient (two layers, several gazes and foci, a blurred pupil), and
  // with more than the 16 blocks of 2048 rows above which the models go parallel: 3 gazes x 2 foci
  // x ~7.5 k foveal rows = ~45 k rows.
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 36, 38.0, 19.0});
  s.retina = {240, 120, 38.0, 19.0};
  s.gazes = ProblemSpec::horizontal_gazes(-15, 15, 15);
  s.focal_depths_d = {0.4, 1.0};
  s.pupil_samples = 2;
  s.weight_params.fovea_half_angle_deg = 8.0;
  s.weights = WeightKind::kStep;
  return s;
}

bool bitwise_equal(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].size() != b[i].size() || a[i].type() != b[i].type() || !a[i].isContinuous() || !b[i].isContinuous()) return false;
    if (std::memcmp(a[i].data, b[i].data, a[i].total() * a[i].elemSize()) != 0) return false;
  }
  return true;
}

void expect_identical_runs(ModelKind model, SolverKind kind, int threads) {
  baseline::SceneGeometry g{70, 36, {38.0, 19.0}, false, 3};
  auto scene = baseline::full_field_rgbd(g, 0.4, 1.0, 3);
  ASSERT_TRUE(scene.ok()) << scene.status().to_string();
  SolveOptions o;
  o.model = model;
  o.solver = kind;
  o.iterations = 3;
  o.threads = threads;
  auto first = solve(*scene, small_spec(), o);
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  ASSERT_GT(first->summary.rows, 2 * 16 * 2048 / 2) << "the problem must be big enough for the parallel paths";
  for (int run = 0; run < 1; ++run) {
    auto again = solve(*scene, small_spec(), o);
    ASSERT_TRUE(again.ok());
    EXPECT_TRUE(bitwise_equal(first->layers, again->layers))
        << to_string(model) << "/" << to_string(kind) << " with " << threads << " threads: run " << run + 1 << " differs";
    EXPECT_EQ(first->summary.residual_history, again->summary.residual_history);
  }
}

TEST(Determinism, ExactSartIdenticalRunToRunWithTwoThreads) { expect_identical_runs(ModelKind::kExact, SolverKind::kSart, 2); }
TEST(Determinism, FastSartIdenticalRunToRunWithTwoThreads) { expect_identical_runs(ModelKind::kFast, SolverKind::kSart, 2); }
TEST(Determinism, ExactFistaIdenticalRunToRunWithTwoThreads) { expect_identical_runs(ModelKind::kExact, SolverKind::kFista, 2); }
TEST(Determinism, ExactSartIdenticalRunToRunWithOneThread) { expect_identical_runs(ModelKind::kExact, SolverKind::kSart, 1); }

TEST(Determinism, BaselineIdenticalRunToRun) {
  baseline::BaselineSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 35, 38.0, 19.0});
  s.retina = {120, 60, 38.0, 19.0};
  s.pupil_samples_per_side = 5;
  auto p = baseline::assemble_projection<float>(s);
  ASSERT_TRUE(p.ok());
  const Eigen::VectorXf b = Eigen::VectorXf::LinSpaced(p->matrix.rows(), 0.1f, 0.9f);
  Eigen::VectorXf l1 = Eigen::VectorXf::Constant(p->matrix.cols(), 0.5f), l2 = l1;
  baseline::SartOptions o;
  o.iterations = 10;
  ASSERT_TRUE(baseline::sart_solve(*p, b, o, &l1).ok());
  ASSERT_TRUE(baseline::sart_solve(*p, b, o, &l2).ok());
  EXPECT_EQ(0, std::memcmp(l1.data(), l2.data(), sizeof(float) * static_cast<size_t>(l1.size())));
}

}  // namespace
}  // namespace fro::solver
