// Products large enough to run the OpenMP loops give the same results with 1 and 2 threads.
#include <gtest/gtest.h>

#include <omp.h>

#include <random>

#include "solver/forward_model.h"
#include "solver/solve.h"
#include "test_util.h"

namespace fro::solver {
namespace {

ModelSetup big_setup() {
  ModelSetup s;
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {128, 64, 38, 19});
  s.retina = {256, 128, 38, 19};  // 32768 rows per view, two views: above the serial threshold
  const optics::ViewerModel eye;
  s.views = {eye_view(eye, {-5, 0}, 0.7, 3), eye_view(eye, {5, 0}, 1.3, 3)};
  s.precompute_budget_bytes = std::uint64_t{1} << 30;
  return s;
}

std::vector<float> products(const ForwardModel& P, int threads, std::vector<float>* adj) {
  omp_set_num_threads(threads);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<float> x(P.cols()), y(P.rows());
  for (auto& v : x) v = u(rng);
  P.apply(x.data(), y.data());
  adj->resize(P.cols());
  P.adjoint(y.data(), adj->data());
  return y;
}

TEST(ParallelTest, ProductsAgreeAcrossThreadCounts) {
  for (ModelKind kind : {ModelKind::kExact, ModelKind::kFast}) {
    auto P = make_forward_model(kind, big_setup());
    ASSERT_TRUE(P.ok());
    std::vector<float> a1, a2;
    const auto y1 = products(**P, 1, &a1), y2 = products(**P, 2, &a2);
    // Rows are independent (exact: bit-equal; fast: OpenCV may split its filter differently).
    for (size_t i = 0; i < y1.size(); ++i) ASSERT_NEAR(y1[i], y2[i], 1e-6f * (1 + y1[i])) << to_string(kind) << " row " << i;
    // The adjoint sums per-thread buffers: equal up to float reassociation.
    for (size_t i = 0; i < a1.size(); ++i) ASSERT_NEAR(a1[i], a2[i], 1e-4f * (1 + std::abs(a1[i]))) << to_string(kind) << " col " << i;
  }
  omp_set_num_threads(omp_get_num_procs());
}

TEST(ParallelTest, SolveWithTwoThreadsStaysBounded) {
  ProblemSpec s = testing::small_spec();
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {128, 64, 38, 19});
  s.retina = {256, 128, 38, 19};
  s.gazes = {{0, 0}};
  s.focal_depths_d = {0.7, 1.3};
  SolveOptions o;
  o.iterations = 3;
  o.threads = 2;
  o.solver = SolverKind::kFista;
  auto r = solve(Scene::single_plane(testing::texture(128, 64, 4), 1.0), s, o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_LT(r->summary.residual_history.back(), r->summary.residual_history.front());
}

}  // namespace
}  // namespace fro::solver
