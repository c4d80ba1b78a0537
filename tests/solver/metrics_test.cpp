#include <gtest/gtest.h>

#include "solver/contrast.h"
#include "solver/metrics.h"
#include "solver/problem.h"
#include "solver/render.h"
#include "solver/solve.h"
#include "test_util.h"

namespace fro::solver {
namespace {

TEST(WeightsTest, StepKeepsTheCentralEightDegreesAndAcuityFallsOff) {
  const optics::ImageSampling retina{120, 60, 38, 19};
  const auto step = retinal_weights(retina, WeightKind::kStep, {});
  const auto acuity = retinal_weights(retina, WeightKind::kAcuity, {});
  EXPECT_EQ(step[30 * 120 + 60], 1.f);
  EXPECT_EQ(step[30 * 120 + 0], 0.f);
  EXPECT_GT(acuity[30 * 120 + 60], acuity[30 * 120 + 0] * 5);  // highest near the axis
  const double e = retinal_eccentricity_deg(retina, 0, 30);
  const double w = 1.0 / 48 / (1.0 / 48 + 0.0275 * e);
  EXPECT_NEAR(acuity[30 * 120 + 0], w * w, 1e-6);
}

TEST(MetricsTest, IdenticalImagesAreAPerfectScore) {
  const optics::ImageSampling retina{64, 32, 38, 19};
  const cv::Mat a = testing::texture(64, 32, 5);
  auto e = compare_retinal(a, a, retina);
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->mse, 0);
  EXPECT_NEAR(e->ssim, 1, 1e-6);
  EXPECT_NEAR(e->fssim, 1, 1e-6);
  EXPECT_EQ(psnr_from_mse(e->mse), 99.0);
}

TEST(MetricsTest, KnownErrorGivesItsPsnr) {
  const optics::ImageSampling retina{64, 32, 38, 19};
  const cv::Mat a = testing::texture(64, 32, 5);
  cv::Mat b = a + 0.1;
  auto e = compare_retinal(b, a, retina);
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(psnr_from_mse(e->mse), 20.0, 1e-3);       // 10 log10(1 / 0.01)
  EXPECT_NEAR(psnr_from_mse(e->acuity_mse), 20.0, 1e-3); // a uniform error is uniform under any weights
  EXPECT_LT(e->ssim, 1.0);
  EXPECT_EQ(compare_retinal(a, cv::Mat(16, 16, CV_32FC1), retina).status().code(), ErrorCode::kInvalidArgument);
}

TEST(MetricsTest, EvaluateRanksASolvedSolutionAboveAFlatOne) {
  ProblemSpec s = testing::small_spec();
  const Scene scene = testing::plane_scene();
  SolveOptions o;
  o.iterations = 10;
  auto solved = solve(scene, s, o);
  ASSERT_TRUE(solved.ok());
  std::vector<cv::Mat> flat(2, cv::Mat(32, 64, CV_32FC1, cv::Scalar(0.25)));
  auto good = evaluate_layers(solved->layers, scene, s, 3), bad = evaluate_layers(flat, scene, s, 3);
  ASSERT_TRUE(good.ok() && bad.ok());
  ASSERT_EQ(good->per_gaze.size(), 3u);
  EXPECT_GT(good->worst_gaze_fpsnr_db, bad->worst_gaze_fpsnr_db + 3);
  EXPECT_GE(good->mean_fpsnr_db, good->worst_gaze_fpsnr_db);
}

TEST(ContrastTest, TheTargetPlaneOnALayerPeaksAtThatLayer) {
  // A picture at the front layer's depth, shown on that layer alone: the curve peaks at 1.6 D.
  ProblemSpec s = testing::small_spec();
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {128, 64, 38, 19});
  s.retina = {128, 64, 38, 19};
  const Scene scene = Scene::single_plane(testing::texture(128, 64, 9), 1.6);
  auto layers = linear_blend(scene, s.stack);
  ASSERT_TRUE(layers.ok());
  ContrastOptions o;
  o.pupil_samples = 5;
  o.focus_step_d = 0.1;
  o.window_deg = 12;
  o.band_min_cpd = 0.5;
  o.band_max_cpd = 1.5;
  auto c = contrast_curve(*layers, scene, s, {0, 0}, o);
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  EXPECT_NEAR(c->peak_d, 1.6, 0.1);
  EXPECT_GT(c->peak_ratio, 0.5);
  EXPECT_LT(c->ratio.front(), c->peak_ratio);
}

TEST(ContrastTest, RefusesABadBand) {
  ContrastOptions o;
  o.band_max_cpd = o.band_min_cpd;
  EXPECT_EQ(validate(o).code(), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace fro::solver
