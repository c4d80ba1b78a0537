#include "optics/pupil_swim.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace fro::optics {
namespace {

const ImageSampling kPaperLayer{700, 350, 38, 19};

TEST(PupilSwim, ReproducesThePapers391Cpd) {
  PupilSwimInput in{1.0, 0.4, 0.0125, {10, 0}};
  auto rep = resolution_report(in, kPaperLayer);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_NEAR(rep->nominal_cpd_x, 9.21, 0.005);
  EXPECT_NEAR(rep->max_cpd_x, 3.91, 0.005);
  EXPECT_NEAR(rep->resolution_loss, 0.425, 0.005);  // the paper: 43 %
}

TEST(PupilSwim, ReproducesThePapers283Cpd) {
  PupilSwimInput in{1.0, 0.4, 0.0125, {22.5, 0}};
  auto rep = resolution_report(in, ImageSampling{3600, 1800, 90, 45});
  ASSERT_TRUE(rep.ok());
  EXPECT_NEAR(rep->nominal_cpd_x, 20.0, 1e-9);
  EXPECT_NEAR(rep->max_cpd_x, 2.83, 0.005);
  EXPECT_NEAR(rep->resolution_loss, 0.1416, 0.002);  // the paper: 14 %
}

TEST(PupilSwim, TracedMatchesTheExactClosedFormOnTheAxes) {
  // On theta_y = 0 the traced hit gives tan dphi = r (d2-d1) tan / (sec^2 + r (d1+d2) tan^2 + r^2 d1 d2 tan^2).
  for (double theta : {-40.0, -10.0, 0.5, 15.0, 60.0, 89.0}) {
    PupilSwimInput in{1.4, 0.4, 0.035, {theta, 0}};
    auto traced = pupil_swim_traced(in);
    ASSERT_TRUE(traced.ok());
    const double t = std::tan(deg_to_rad(theta)), r = 0.035, d1 = 1.4, d2 = 0.4;
    const double exact = rad_to_deg(std::atan(r * (d2 - d1) * t / (1 + t * t + r * (d1 + d2) * t * t + r * r * d1 * d2 * t * t)));
    EXPECT_NEAR(traced->dphi_x_deg, exact, 1e-10) << theta;
    EXPECT_NEAR(traced->dphi_y_deg, 0.0, 1e-12);
    auto closed = pupil_swim_closed_form(in);
    EXPECT_NEAR(closed->dphi_x_deg, exact, 0.01 * std::abs(exact) + 1e-12) << theta;
  }
}

TEST(PupilSwim, GazeNearZeroHasNoZeroOverZero) {
  for (double theta : {0.0, 1e-300, -1e-12, 1e-6}) {
    PupilSwimInput in{1.0, 0.4, 0.0125, {theta, theta}};
    auto a = pupil_swim_closed_form(in);
    auto b = pupil_swim_traced(in);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_TRUE(std::isfinite(a->dphi_x_deg) && std::isfinite(a->dphi_y_deg));
    EXPECT_TRUE(std::isfinite(b->dphi_x_deg) && std::isfinite(b->dphi_y_deg));
    EXPECT_NEAR(a->dphi_x_deg, 0.0, 1e-5);
    EXPECT_NEAR(b->dphi_x_deg, 0.0, 1e-5);
  }
  // Small-angle slope: dphi ~ r (d2 - d1) theta.
  auto s = pupil_swim_traced({1.0, 0.4, 0.0125, {1e-4, 0}});
  EXPECT_NEAR(s->dphi_x_deg / 1e-4, 0.0125 * -0.6, 1e-9);
}

TEST(PupilSwim, NearNinetyDegreesStaysFiniteAndBeyondIsRefused) {
  for (double theta : {89.0, 89.999, 90.0 - 1e-9}) {
    auto a = pupil_swim_closed_form({1.0, 0.4, 0.0125, {theta, 0}});
    auto b = pupil_swim_traced({1.0, 0.4, 0.0125, {theta, 0}});
    ASSERT_TRUE(a.ok() && b.ok()) << theta;
    EXPECT_TRUE(std::isfinite(a->dphi_x_deg) && std::isfinite(b->dphi_x_deg));
    EXPECT_LT(std::abs(a->dphi_x_deg), 1.0);
  }
  for (double theta : {90.0, -90.0, 91.0, 1e9}) {
    auto r = pupil_swim_closed_form({1.0, 0.4, 0.0125, {theta, 0}});
    EXPECT_EQ(r.status().code(), ErrorCode::kOutOfRange) << theta;
    EXPECT_NE(r.status().message().find("90"), std::string::npos);
  }
}

TEST(PupilSwim, NoAxisOrEqualDepthsMeansNoSwim) {
  auto r0 = pupil_swim_traced({1.0, 0.4, 0.0, {20, 10}});
  EXPECT_DOUBLE_EQ(r0->dphi_x_deg, 0.0);
  EXPECT_DOUBLE_EQ(r0->dphi_y_deg, 0.0);
  auto same = pupil_swim_closed_form({0.7, 0.7, 0.0125, {20, 10}});
  EXPECT_DOUBLE_EQ(same->dphi_x_deg, 0.0);
  auto rep = resolution_report({0.7, 0.7, 0.0125, {20, 10}}, kPaperLayer);
  EXPECT_DOUBLE_EQ(rep->resolution_loss, 1.0);
}

TEST(PupilSwim, LayerAtInfinity) {
  auto a = pupil_swim_closed_form({1.0, 0.0, 0.0125, {10, 0}});
  auto b = pupil_swim_traced({1.0, 0.0, 0.0125, {10, 0}});
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NEAR(a->dphi_x_deg, b->dphi_x_deg, 1e-4);
  EXPECT_LT(a->dphi_x_deg, 0);
}

TEST(PupilSwim, BadInputNamesTheArgument) {
  const double inf = std::numeric_limits<double>::infinity(), nan = std::nan("");
  EXPECT_NE(pupil_swim_traced({-1, 0.4, 0.0125, {}}).status().message().find("d1"), std::string::npos);
  EXPECT_NE(pupil_swim_traced({1, nan, 0.0125, {}}).status().message().find("d2 is NaN"), std::string::npos);
  EXPECT_NE(pupil_swim_traced({1, 0.4, inf, {}}).status().message().find("axis_distance_m is infinite"), std::string::npos);
  EXPECT_NE(pupil_swim_traced({1, 0.4, -0.01, {}}).status().message().find("axis_distance_m"), std::string::npos);
  EXPECT_NE(pupil_swim_traced({1, 0.4, 0.01, {inf, 0}}).status().message().find("theta_x_deg is infinite"), std::string::npos);
  EXPECT_NE(pupil_swim_traced({1, 0.4, 0.01, {0, nan}}).status().message().find("theta_y_deg is NaN"), std::string::npos);
  // A layer inside the rotation radius: the pupil would swing through it.
  EXPECT_EQ(pupil_swim_traced({100, 0.4, 0.0125, {}}).status().code(), ErrorCode::kOutOfRange);
}

TEST(PupilSwim, ClosedFormAgreesWithTracedAcrossTheDomain) {
  auto err = compare_closed_form_with_traced({1.0, 0.4, 0.0125, {}}, 60.0, 61);
  ASSERT_TRUE(err.ok());
  // Measured bound, recorded in docs/OPTICS.md; the test guards against regressions of the formula.
  // Measured 8.5e-6 deg on both axes (docs/OPTICS.md); a wrong sign or factor moves it by >1e-3.
  EXPECT_LT(err->max_abs_diff_x_deg, 2e-5);
  EXPECT_LT(err->max_abs_diff_y_deg, 2e-5);
  EXPECT_GT(err->max_abs_diff_x_deg, 0.0);  // the traced geometry has the r^2 d1 d2 term Eq. 1 lacks
}

TEST(LossMap, IsSymmetricAndOneAtTheCentre) {
  auto map = resolution_loss_map({1.0, 0.4, 0.0125, {}}, kPaperLayer, 20, 10, 41, 21);
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(map->loss.size(), 41u * 21u);
  EXPECT_NEAR(map->loss[10 * 41 + 20], 1.0, 1e-12);
  EXPECT_NEAR(map->loss[0], map->loss[41 * 21 - 1], 1e-12);
  EXPECT_LT(map->loss[0], 0.5);
  EXPECT_FALSE(resolution_loss_map({}, kPaperLayer, 90, 10, 41, 21).ok());
}

}  // namespace
}  // namespace fro::optics
