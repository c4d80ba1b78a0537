// Colour in one pass: the batched products (ForwardModel::apply_channels / adjoint_channels over
// interleaved channels) against the single-channel products, and a colour solve against three grey
// solves of its channels.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <vector>

#include <opencv2/core.hpp>

#include "solver/forward_model.h"
#include "solver/ray_geometry.h"
#include "solver/solve.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using testing::random_vector;

ModelSetup setup_of(optics::LayerStack stack, optics::ImageSampling retina, const optics::ViewerModel& eye,
                    const std::vector<double>& focal, int samples, bool step) {
  ModelSetup s;
  s.stack = std::move(stack);
  s.retina = retina;
  for (double f : focal)
    for (const auto& g : ProblemSpec::horizontal_gazes(-10, 10, 10)) s.views.push_back(eye_view(eye, g, f, samples));
  if (step) {
    const auto w = retinal_weights(retina, WeightKind::kStep, {});
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0) s.kept_rows.push_back(static_cast<std::int32_t>(i));
  }
  s.precompute_budget_bytes = std::uint64_t{1} << 30;
  return s;
}

// Largest |batched - per channel| over the largest |per channel|.
double relative_max_difference(const std::vector<float>& batched, const std::vector<float>& single) {
  double d = 0, m = 0;
  for (size_t i = 0; i < batched.size(); ++i)
    d = std::max(d, std::abs(static_cast<double>(batched[i]) - single[i])), m = std::max(m, std::abs(static_cast<double>(single[i])));
  return m > 0 ? d / m : d;
}

// Channel c of apply_channels / adjoint_channels against apply / adjoint of channel c alone.
void expect_batched_matches_single(const ForwardModel& P, int C, const char* what) {
  const size_t n = static_cast<size_t>(P.cols()), m = static_cast<size_t>(P.rows());
  const auto x = random_vector(n * C, 11 + C), y = random_vector(m * C, 17 + C);
  std::vector<float> px(m * C, -7.f), pty(n * C, -7.f);  // overwritten in full
  P.apply_channels(x.data(), px.data(), C);
  P.adjoint_channels(y.data(), pty.data(), C);
  std::vector<float> px_single(m * C), pty_single(n * C), xc(n), yc(m), out_x(n), out_y(m);
  for (int c = 0; c < C; ++c) {
    for (size_t i = 0; i < n; ++i) xc[i] = x[i * C + c];
    for (size_t r = 0; r < m; ++r) yc[r] = y[r * C + c];
    P.apply(xc.data(), out_y.data());
    P.adjoint(yc.data(), out_x.data());
    for (size_t r = 0; r < m; ++r) px_single[r * C + c] = out_y[r];
    for (size_t i = 0; i < n; ++i) pty_single[i * C + c] = out_x[i];
  }
  EXPECT_LT(relative_max_difference(px, px_single), 1e-6) << what << ", C = " << C << ": apply";
  EXPECT_LT(relative_max_difference(pty, pty_single), 1e-6) << what << ", C = " << C << ": adjoint";
}

void expect_batched_matches_single(ModelKind kind, const ModelSetup& s, const char* what, const char* expect_name = nullptr) {
  auto P = make_forward_model(kind, s);
  ASSERT_TRUE(P.ok()) << P.status().to_string();
  if (expect_name) {
    ASSERT_EQ((*P)->name(), expect_name) << what;
  }
  for (int C : {1, 2, 3, 4, 5}) expect_batched_matches_single(**P, C, what);
}

const optics::ImageSampling kRetina{64, 32, 38, 19};

TEST(ColourBatchTest, FastProductsMatchPerChannelAllRows) {
  expect_batched_matches_single(ModelKind::kFast,
                                setup_of(optics::LayerStack::with_depths({1.6, 0.4}, kRetina), kRetina,
                                         optics::ViewerModel::paper_eye(), {0.4, 1.0, 1.6}, 3, false),
                                "fast, all rows");
}

TEST(ColourBatchTest, FastProductsMatchPerChannelStepWeights) {
  expect_batched_matches_single(ModelKind::kFast,
                                setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19},
                                         optics::ViewerModel::paper_eye(), {0.4, 0.7, 1.0}, 11, true),
                                "fast, step weights, 11x11 samples");
}

TEST(ColourBatchTest, FastProductsMatchPerChannelWithFilter2DKernelsAndThreeLayers) {
  optics::ViewerModel eye = optics::ViewerModel::paper_eye();
  eye.pupil_radius_m = 0.08;  // an unphysical blur, so that some kernels take the filter2D path
  const ModelSetup s = setup_of(optics::LayerStack::with_depths({1.6, 0.4}, {96, 48, 38, 19}), {96, 48, 38, 19}, eye,
                                {0.4, 1.6}, 15, true);
  const detail::DiskKernel k = detail::disk_blur_kernel(s.views.front(), s.stack.layers.front());
  ASSERT_GT(static_cast<size_t>(std::count_if(k.weights.begin(), k.weights.end(), [](float w) { return w != 0.f; })),
            detail::kFastModelMaxDirectTaps)
      << "the case must take the filter2D path";
  expect_batched_matches_single(ModelKind::kFast, s, "fast, filter2D kernels");
  // Three layers (the warp's layer loop beyond the two-layer case), one of them one pixel high.
  optics::LayerStack three;
  three.layers = {{1.6, {64, 32, 38, 19}}, {1.0, {64, 1, 38, 19}}, {0.4, {48, 24, 38, 19}}};
  expect_batched_matches_single(ModelKind::kFast,
                                setup_of(three, kRetina, optics::ViewerModel::paper_eye(), {0.4, 1.0}, 3, false),
                                "fast, three layers");
}

TEST(ColourBatchTest, ExactProductsMatchPerChannelPrecomputedAndMatrixFree) {
  ModelSetup s = setup_of(optics::LayerStack::with_depths({1.6, 0.4}, kRetina), kRetina, optics::ViewerModel::paper_eye(),
                          {0.4, 1.0, 1.6}, 3, false);
  expect_batched_matches_single(ModelKind::kExact, s, "exact, all rows", "exact (merged sparse rows, windows)");
  ModelSetup step = setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19},
                             optics::ViewerModel::paper_eye(), {0.4, 1.0}, 5, true);
  expect_batched_matches_single(ModelKind::kExact, step, "exact, step weights", "exact (merged sparse rows, windows)");
  s.precompute_budget_bytes = 0;
  expect_batched_matches_single(ModelKind::kExact, s, "exact, matrix-free", "exact (matrix-free)");
}

// A colour scene whose channels converge at different speeds: a texture, a faint copy, a flat field.
Scene uneven_colour_scene() {
  cv::Mat tex = testing::texture(64, 32, 3, 1);
  cv::Mat faint = 0.5 + 0.3 * (tex - 0.5), flat(32, 64, CV_32FC1, cv::Scalar(0.4));
  cv::Mat colour;
  cv::merge(std::vector<cv::Mat>{tex, faint, flat}, colour);
  return Scene::single_plane(colour, 1.0);
}

Scene channel_of(const Scene& scene, int c) {
  Scene grey = scene;
  for (size_t i = 0; i < grey.planes.size(); ++i) cv::extractChannel(scene.planes[i].color, grey.planes[i].color, c);
  return grey;
}

// The colour solve against one grey solve per channel (the same Solver: the same model).
void expect_colour_equals_grey(const SolveOptions& o, bool expect_uneven_stops) {
  const ProblemSpec spec = testing::small_spec();
  auto solver = Solver::create(spec, o);
  ASSERT_TRUE(solver.ok()) << solver.status().to_string();
  const Scene colour = uneven_colour_scene();
  auto rc = (*solver)->solve(colour);
  ASSERT_TRUE(rc.ok()) << rc.status().to_string();
  ASSERT_EQ(rc->layers.front().channels(), 3);
  std::set<int> iterations;
  for (int c = 0; c < 3; ++c) {
    auto rg = (*solver)->solve(channel_of(colour, c));
    ASSERT_TRUE(rg.ok()) << rg.status().to_string();
    iterations.insert(rg->summary.iterations);
    for (size_t j = 0; j < rg->layers.size(); ++j) {
      cv::Mat got;
      cv::extractChannel(rc->layers[j], got, c);
      EXPECT_LT(cv::norm(got, rg->layers[j], cv::NORM_INF), 1e-6) << "channel " << c << ", layer " << j;
    }
    if (c == 0) {
      EXPECT_EQ(rc->summary.iterations, rg->summary.iterations);
      EXPECT_EQ(rc->summary.termination, rg->summary.termination);
      ASSERT_EQ(rc->summary.residual_history.size(), rg->summary.residual_history.size());
      for (size_t i = 0; i < rg->summary.residual_history.size(); ++i)
        EXPECT_NEAR(rc->summary.residual_history[i], rg->summary.residual_history[i], 1e-6 * rg->summary.residual_history[0]);
    }
  }
  if (expect_uneven_stops) {
    EXPECT_GT(iterations.size(), 1u) << "the channels must stop at different iterations (all at " << *iterations.begin() << ")";
  }
}

SolveOptions options(ModelKind model, SolverKind solver, double tolerance, double prior, StartKind start) {
  SolveOptions o;
  o.model = model;
  o.solver = solver;
  o.iterations = 40;
  o.tolerance = tolerance;
  o.prior_weight = prior;
  o.start = start;
  return o;
}

TEST(ColourBatchTest, ColourSartEqualsGreySolvesWithPerChannelStops) {
  expect_colour_equals_grey(options(ModelKind::kFast, SolverKind::kSart, 0.02, 0, StartKind::kHalf), true);
  expect_colour_equals_grey(options(ModelKind::kExact, SolverKind::kSart, 0.02, 0, StartKind::kHalf), true);
}

TEST(ColourBatchTest, ColourSartEqualsGreySolvesWithPriorAndBlendStart) {
  expect_colour_equals_grey(options(ModelKind::kFast, SolverKind::kSart, 0, 0.5, StartKind::kBlend), false);
  expect_colour_equals_grey(options(ModelKind::kExact, SolverKind::kSart, 0.01, 0.5, StartKind::kBlend), false);
}

TEST(ColourBatchTest, ColourFistaEqualsGreySolves) {
  expect_colour_equals_grey(options(ModelKind::kFast, SolverKind::kFista, 0.05, 0, StartKind::kHalf), true);
  expect_colour_equals_grey(options(ModelKind::kExact, SolverKind::kFista, 0, 0.5, StartKind::kBlend), false);
}

TEST(ColourBatchTest, CancelEndsEveryChannel) {
  SolveOptions o = options(ModelKind::kFast, SolverKind::kSart, 0, 0, StartKind::kHalf);
  int polls = 0;
  o.cancel = [&] { return ++polls > 3; };
  auto solver = Solver::create(testing::small_spec(), o);
  ASSERT_TRUE(solver.ok());
  auto r = (*solver)->solve(uneven_colour_scene());
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->summary.termination, Termination::kCancelled);
  EXPECT_EQ(r->summary.iterations, 3);
  EXPECT_EQ(polls, 4) << "one poll per iteration for all channels together";
}

// "Parallel" prefix: the solver_threads ctest entry (label "threads", the TSan stage) runs Parallel*.
TEST(ParallelColourBatchTest, BatchedProductsAndColourSolvesRepeatBitwise) {
  // 240x120 retina, 9 views, all rows: above the 32768-row threshold of the parallel paths.
  const ModelSetup s = setup_of(optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38, 19}), {240, 120, 38, 19},
                                optics::ViewerModel::paper_eye(), {0.4, 0.7, 1.0}, 3, false);
  for (ModelKind kind : {ModelKind::kFast, ModelKind::kExact}) {
    auto P = make_forward_model(kind, s);
    ASSERT_TRUE(P.ok());
    ASSERT_GT((*P)->rows(), 32768);
    const auto x = random_vector(static_cast<size_t>((*P)->cols()) * 3, 5), y = random_vector(static_cast<size_t>((*P)->rows()) * 3, 6);
    auto run = [&](int threads, std::vector<float>* px, std::vector<float>* pty) {
      omp_set_num_threads(threads);
      px->assign(y.size(), -1.f);
      pty->assign(x.size(), -1.f);
      (*P)->apply_channels(x.data(), px->data(), 3);
      (*P)->adjoint_channels(y.data(), pty->data(), 3);
    };
    std::vector<float> a1, b1, a2, b2, a3, b3;
    run(1, &a1, &b1);
    run(2, &a2, &b2);
    run(2, &a3, &b3);
    omp_set_num_threads(omp_get_num_procs());
    EXPECT_EQ(a2, a3) << to_string(kind);
    EXPECT_EQ(b2, b3) << to_string(kind);
    if (kind == ModelKind::kFast) {  // the fast model's products do not depend on the thread count
      EXPECT_EQ(a1, a2);
      EXPECT_EQ(b1, b2);
    }
    EXPECT_LT(relative_max_difference(a1, a2), 1e-6);
    EXPECT_LT(relative_max_difference(b1, b2), 1e-6);
  }
  // A colour solve, twice with 2 threads: the same bits.
  ProblemSpec spec = testing::small_spec();
  spec.retina = {240, 120, 38, 19};
  SolveOptions o = options(ModelKind::kExact, SolverKind::kSart, 0, 0, StartKind::kHalf);
  o.iterations = 3;
  o.threads = 2;
  auto solver = Solver::create(spec, o);
  ASSERT_TRUE(solver.ok()) << solver.status().to_string();
  const Scene scene = testing::plane_scene(1.0, 64, 32, 3);
  auto r1 = (*solver)->solve(scene), r2 = (*solver)->solve(scene);
  omp_set_num_threads(omp_get_num_procs());
  ASSERT_TRUE(r1.ok() && r2.ok());
  EXPECT_EQ(r1->summary.residual_history, r2->summary.residual_history);
  for (size_t j = 0; j < r1->layers.size(); ++j) EXPECT_EQ(cv::norm(r1->layers[j], r2->layers[j], cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace fro::solver
