// Fast targets (blur + warp per scene plane, composited with blurred alpha) against the traced
// targets they stand in for.
#include <gtest/gtest.h>

#include <cmath>

#include "solver/problem.h"
#include "solver/ray_geometry.h"
#include "solver/solve.h"
#include "solver/targets.h"
#include "test_util.h"

namespace fro::solver {
namespace {

using testing::plane_scene;
using testing::small_spec;
using testing::texture;

std::vector<View> views_of(const ProblemSpec& spec) {
  std::vector<View> views;
  for (double f : spec.focal_depths_d)
    for (const auto& g : spec.gazes) views.push_back(eye_view(spec.eye, g, f, spec.pupil_samples));
  return views;
}

// Traced targets in the fast renderer's layout: [c * rows + v * R + r].
std::vector<float> traced(const Scene& scene, const ProblemSpec& spec, const std::vector<View>& views, int channels) {
  const auto pixels = detail::all_pixels(spec.retina);
  const size_t R = pixels.size(), rows = R * views.size();
  std::vector<float> out(rows * channels), planar(R * channels);
  const detail::PreparedScene prepared = detail::prepare_scene(scene, detail::rig_fov(spec.stack), channels);
  for (size_t v = 0; v < views.size(); ++v) {
    detail::render_scene_pixels(prepared, views[v], spec.retina, pixels, planar.data());
    for (int c = 0; c < channels; ++c)
      std::copy(planar.begin() + c * R, planar.begin() + (c + 1) * R, out.begin() + c * rows + v * R);
  }
  return out;
}

double rms_difference(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return std::sqrt(s / static_cast<double>(a.size()));
}

TEST(FastTargets, AnOpaquePlaneMatchesTheTracedTargets) {
  ProblemSpec spec = small_spec();
  spec.pupil_samples = 7;
  const auto views = views_of(spec);
  const Scene scene = plane_scene(1.0);
  std::vector<float> fast;
  ASSERT_TRUE(detail::render_scene_targets_fast(scene, detail::rig_fov(spec.stack), views, spec.retina, {}, 1, fast).ok());
  const std::vector<float> exact = traced(scene, spec, views, 1);
  ASSERT_EQ(fast.size(), exact.size());
  // The fast model's own error against the exact one (docs/SOLVER.md), on a high-contrast texture.
  const double rms = rms_difference(fast, exact);
  EXPECT_LT(rms, 0.03) << rms;
  EXPECT_GT(rms, 0.0);  // an approximation, not the same renderer
}

// Front (1.2 D): opaque on the left half of a 64 x 32 field; back (0.8 D): everywhere. Images of
// `type` (CV_32FC1 or CV_32FC3) and one colour each.
Scene half_occluded_scene(int type, const cv::Scalar& front_colour, const cv::Scalar& back_colour) {
  Scene scene;
  ScenePlane front, back;
  front.color = cv::Mat(32, 64, type, front_colour);
  front.alpha = cv::Mat(32, 64, CV_32FC1, cv::Scalar(0));
  front.alpha(cv::Rect(0, 0, 32, 32)).setTo(1);
  front.depth_d = 1.2;
  back.color = cv::Mat(32, 64, type, back_colour);
  back.depth_d = 0.8;
  scene.planes = {back, front};  // file order does not matter: front to back by depth
  return scene;
}

// Far from the front plane's edge, fast and traced targets agree with the plane that is seen (near
// it the fast one is approximate): channel c is left[c] on the left, right[c] on the right.
void expect_occlusion(const Scene& scene, int channels, const std::vector<float>& left, const std::vector<float>& right) {
  ProblemSpec spec = small_spec();
  spec.gazes = {{0, 0}};
  spec.focal_depths_d = {1.0};
  const auto views = views_of(spec);
  std::vector<float> fast;
  ASSERT_TRUE(detail::render_scene_targets_fast(scene, detail::rig_fov(spec.stack), views, spec.retina, {}, channels, fast).ok());
  const std::vector<float> exact = traced(scene, spec, views, channels);
  ASSERT_EQ(fast.size(), exact.size());
  const std::int64_t rows = 64 * 32;
  for (int c = 0; c < channels; ++c)
    for (int r : {8, 16, 24}) {
      const std::int64_t l = c * rows + r * 64 + 8, rr = c * rows + r * 64 + 56;
      EXPECT_NEAR(fast[l], left[c], 0.02f) << channels << " channels, channel " << c;
      EXPECT_NEAR(fast[rr], right[c], 0.02f) << channels << " channels, channel " << c;
      EXPECT_NEAR(fast[l], exact[l], 0.02f);
      EXPECT_NEAR(fast[rr], exact[rr], 0.02f);
    }
}

TEST(FastTargets, AFrontPlaneOccludesTheOneBehindIt) {
  expect_occlusion(half_occluded_scene(CV_32FC1, cv::Scalar(0.9), cv::Scalar(0.2)), 1, {0.9f}, {0.2f});
}

// Colour planes with alpha: each channel premultiplied by the front plane's alpha, and one target
// channel of a colour scene is the mean of its three, as the traced targets take them.
TEST(FastTargets, AColourFrontPlaneOccludesByItsAlphaInThreeChannelsAndInTheirMean) {
  const Scene scene = half_occluded_scene(CV_32FC3, cv::Scalar(0.9, 0.5, 0.1), cv::Scalar(0.2, 0.4, 0.6));
  expect_occlusion(scene, 3, {0.9f, 0.5f, 0.1f}, {0.2f, 0.4f, 0.6f});
  expect_occlusion(scene, 1, {0.5f}, {0.4f});
}

TEST(FastTargets, AnEmptySliceAddsNothing) {
  ProblemSpec spec = small_spec();
  const auto views = views_of(spec);
  Scene one = plane_scene(1.0);
  Scene two = one;
  ScenePlane empty;
  empty.color = texture(64, 32, 5);
  empty.alpha = cv::Mat(32, 64, CV_32FC1, cv::Scalar(0));
  empty.depth_d = 1.4;
  two.planes.push_back(empty);
  std::vector<float> a, b;
  ASSERT_TRUE(detail::render_scene_targets_fast(one, detail::rig_fov(spec.stack), views, spec.retina, {}, 1, a).ok());
  ASSERT_TRUE(detail::render_scene_targets_fast(two, detail::rig_fov(spec.stack), views, spec.retina, {}, 1, b).ok());
  EXPECT_EQ(a, b);
}

TEST(FastTargets, ASolveWithFastTargetsSaysSoAndFitsThem) {
  SolveOptions o;
  o.iterations = 10;
  o.model = ModelKind::kFast;
  o.targets = TargetKind::kFast;
  auto r = solve(plane_scene(1.0), small_spec(), o);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  EXPECT_EQ(r->summary.targets, "fast");
  EXPECT_LT(r->summary.residual_history.back(), r->summary.residual_history.front());
  EXPECT_EQ(parse_target_kind("traced").status().code(), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace fro::solver
