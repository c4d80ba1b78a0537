// patched_warm_start: the previous layers where the blend did not change, the new blend where it
// did, grown by the margin; bad inputs refused naming the problem.
#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "optics/layer_stack.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/solve.h"

namespace fro::solver {
namespace {

TEST(PatchedWarmStart, TakesTheNewBlendExactlyWhereTheBlendChangedGrownByTheMargin) {
  const cv::Mat previous(20, 30, CV_32FC3, cv::Scalar(0.1, 0.2, 0.3));
  const cv::Mat blend_before(20, 30, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
  cv::Mat blend = blend_before.clone();
  blend.at<cv::Vec3f>(10, 15)[2] = 0.9f;  // one channel of one pixel changes
  blend.at<cv::Vec3f>(0, 0) = cv::Vec3f(0.7f, 0.7f, 0.7f);  // and a corner pixel (the margin is clipped there)
  for (int margin : {0, 2}) {
    SCOPED_TRACE("margin " + std::to_string(margin));
    double fraction = -1;
    auto start = patched_warm_start({previous}, {blend_before}, {blend}, margin, &fraction);
    ASSERT_TRUE(start.ok()) << start.status().to_string();
    ASSERT_EQ(start->size(), 1u);
    const cv::Mat& s = start->front();
    int patched = 0;
    for (int r = 0; r < s.rows; ++r)
      for (int c = 0; c < s.cols; ++c) {
        const bool near_centre = std::abs(r - 10) <= margin && std::abs(c - 15) <= margin;
        const bool near_corner = r <= margin && c <= margin;
        const cv::Vec3f want = near_centre || near_corner ? blend.at<cv::Vec3f>(r, c) : previous.at<cv::Vec3f>(r, c);
        ASSERT_EQ(s.at<cv::Vec3f>(r, c), want) << r << ", " << c;
        patched += near_centre || near_corner ? 1 : 0;
      }
    EXPECT_DOUBLE_EQ(fraction, patched / 600.0);
  }
  // Nothing changed: the previous layers, bit for bit.
  auto same = patched_warm_start({previous}, {blend_before}, {blend_before}, 2);
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(cv::norm(same->front(), previous, cv::NORM_INF), 0.0);
}

TEST(PatchedWarmStart, OneChannelLayersAndTwoLayersOfTheirOwnSizes) {
  const cv::Mat front(8, 8, CV_32FC1, cv::Scalar(0.2)), back(4, 6, CV_32FC1, cv::Scalar(0.4));
  cv::Mat back_blend(4, 6, CV_32FC1, cv::Scalar(0.6));
  cv::Mat changed = back_blend.clone();
  changed.at<float>(3, 5) = 0.1f;
  auto start = patched_warm_start({front, back}, {front, back_blend}, {front, changed}, 0);
  ASSERT_TRUE(start.ok()) << start.status().to_string();
  EXPECT_EQ(cv::norm((*start)[0], front, cv::NORM_INF), 0.0);
  EXPECT_EQ((*start)[1].at<float>(3, 5), 0.1f);
  EXPECT_EQ((*start)[1].at<float>(0, 0), 0.4f);
}

TEST(PatchedWarmStart, RefusesMismatchedLayersAndABadMargin) {
  const cv::Mat a(4, 4, CV_32FC1, cv::Scalar(0.5)), b(4, 5, CV_32FC1, cv::Scalar(0.5)), c3(4, 4, CV_32FC3, cv::Scalar::all(0.5));
  auto size = patched_warm_start({a}, {a}, {b}, 1);
  ASSERT_FALSE(size.ok());
  EXPECT_EQ(size.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(size.status().message().find("layer 0: the layers and blends differ in size or type"), std::string::npos) << size.status().message();
  EXPECT_FALSE(patched_warm_start({a}, {a}, {c3}, 1).ok());
  EXPECT_FALSE(patched_warm_start({a}, {a, a}, {a}, 1).ok());
  EXPECT_FALSE(patched_warm_start({}, {}, {}, 1).ok());
  auto margin = patched_warm_start({a}, {a}, {a}, 65);
  ASSERT_FALSE(margin.ok());
  EXPECT_NE(margin.status().message().find("margin_px must be in [0, 64], got 65"), std::string::npos);
  EXPECT_FALSE(patched_warm_start({a}, {a}, {a}, -1).ok());
}

bool same_bits(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].size() != b[i].size() || a[i].type() != b[i].type() || cv::norm(a[i], b[i], cv::NORM_INF) != 0) return false;
  return true;
}

// The incremental blend is the full blend, bit for bit, frame after frame of a moving object (in
// colour and in grey, layers of two sizes), and it recomputes only part of the layers.
TEST(UpdateLinearBlend, EqualsTheFullBlendFrameAfterFrame) {
  const optics::LayerStack stack = optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38.0, 19.0});
  for (bool grey : {false, true}) {
    SCOPED_TRACE(grey ? "grey" : "colour");
    baseline::SceneGeometry g;
    g.width = 140, g.height = 70, g.grey = grey;
    auto frames = baseline::moving_object_sequence(g, 1.0, 0.4, 0.10, 0.5, 4);
    ASSERT_TRUE(frames.ok()) << frames.status().to_string();
    auto blend = linear_blend(frames->front(), stack);
    ASSERT_TRUE(blend.ok());
    for (size_t f = 1; f < frames->size(); ++f) {
      auto updated = update_linear_blend((*frames)[f - 1], *blend, (*frames)[f], stack);
      auto full = linear_blend((*frames)[f], stack);
      ASSERT_TRUE(updated.ok() && full.ok()) << updated.status().to_string();
      EXPECT_TRUE(same_bits(*updated, *full)) << "frame " << f;
      EXPECT_FALSE(same_bits(*blend, *full)) << "frame " << f << ": the object moved, the blend must change";
      blend = std::move(updated);
    }
  }
}

TEST(UpdateLinearBlend, AnotherStructureIsBlendedInFull) {
  const optics::LayerStack stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 35, 38.0, 19.0});
  const Scene a = Scene::single_plane(cv::Mat(35, 70, CV_32FC1, cv::Scalar(0.3)), 0.7);
  const Scene b = Scene::single_plane(cv::Mat(35, 70, CV_32FC1, cv::Scalar(0.6)), 0.5);  // another depth
  auto blend_a = linear_blend(a, stack);
  ASSERT_TRUE(blend_a.ok());
  auto updated = update_linear_blend(a, *blend_a, b, stack);
  auto full = linear_blend(b, stack);
  ASSERT_TRUE(updated.ok() && full.ok());
  EXPECT_TRUE(same_bits(*updated, *full));
  // A previous blend of the wrong size is not trusted either.
  std::vector<cv::Mat> wrong = {cv::Mat(3, 3, CV_32FC1, cv::Scalar(0)), cv::Mat(3, 3, CV_32FC1, cv::Scalar(0))};
  auto fresh = update_linear_blend(a, wrong, b, stack);
  ASSERT_TRUE(fresh.ok());
  EXPECT_TRUE(same_bits(*fresh, *full));
}

// What the patched start is for: a stream of a moving object, five SART iterations a frame, ends
// its frames with a smaller residual from the patched start than from the previous layers alone
// (which leave the object ghosting where it was), and the gap grows as the object moves on.
TEST(PatchedWarmStart, AMovingObjectsStreamEndsItsFramesCloserToTheTargets) {
  ProblemSpec spec;
  spec.stack = optics::LayerStack::with_depths({1.0, 0.4}, {140, 70, 38.0, 19.0});
  spec.retina = {140, 70, 38.0, 19.0};
  spec.gazes = ProblemSpec::horizontal_gazes(-10, 10, 10);
  spec.focal_depths_d = {0.4, 0.7, 1.0};
  spec.pupil_samples = 3;
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.iterations = 5;
  baseline::SceneGeometry g;
  g.width = 140, g.height = 70, g.grey = true;
  auto frames = baseline::moving_object_sequence(g, 1.0, 0.4, 0.10, 2.0, 6);
  ASSERT_TRUE(frames.ok());
  auto warm = Solver::create(spec, o), patched = Solver::create(spec, o);
  ASSERT_TRUE(warm.ok() && patched.ok());
  auto first = (*warm)->solve(frames->front());
  ASSERT_TRUE(first.ok()) << first.status().to_string();
  std::vector<cv::Mat> warm_layers = first->layers, patched_layers = first->layers;
  auto blend = linear_blend(frames->front(), spec.stack);
  ASSERT_TRUE(blend.ok());
  double warm_last = 0, patched_last = 0;
  for (size_t f = 1; f < frames->size(); ++f) {
    auto w = (*warm)->solve((*frames)[f], &warm_layers);
    auto next_blend = update_linear_blend((*frames)[f - 1], *blend, (*frames)[f], spec.stack);
    ASSERT_TRUE(w.ok() && next_blend.ok());
    auto start = patched_warm_start(patched_layers, *blend, *next_blend, 2);
    ASSERT_TRUE(start.ok());
    auto p = (*patched)->solve((*frames)[f], &*start);
    ASSERT_TRUE(p.ok()) << p.status().to_string();
    warm_layers = w->layers, patched_layers = p->layers, blend = std::move(next_blend);
    warm_last = w->summary.residual_history.back(), patched_last = p->summary.residual_history.back();
    EXPECT_LT(patched_last, warm_last) << "frame " << f;
  }
  EXPECT_LT(patched_last, 0.5 * warm_last) << "patched " << patched_last << ", warm " << warm_last;
}

}  // namespace
}  // namespace fro::solver
