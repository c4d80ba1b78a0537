// The axis fit on synthetic measurements: the templated geometry against optics/pupil_swim.h, the
// recovery of r and the stage offset under noise, and the degenerate plans it must refuse.
#include <random>

#include <gtest/gtest.h>

#include "calib/axis_fit.h"
#include "calib/axis_model.h"
#include "optics/pupil_swim.h"

namespace fro::calib {
namespace {

AxisGeometry paper_geometry() {
  AxisGeometry g;
  g.front = {1.0, {700, 350, 38.0, 19.0}};
  g.back = {0.4, {700, 350, 38.0, 19.0}};
  g.camera = {1280, 720, 29.86, 17.06};
  return g;
}

// What a perfect rig reports at `angles`, plus Gaussian noise on the front column.
std::vector<AxisMeasurement> synthesize(const AxisGeometry& g, const AxisParams& truth, const std::vector<double>& angles,
                                        double noise_px, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<AxisMeasurement> out;
  for (double a : angles) {
    AxisMeasurement m;
    m.stage_angle_deg = a;
    m.back_cross_px = {gaze_back_col(g, 35.0, a), 174.5};
    m.front_cross_px = {predict_front_col(g, truth, AxisModel::kTraced, a, m.back_cross_px[0]) + noise(rng), 174.5};
    m.back_seen_camera_px = {predict_back_camera_col(g, truth, a, m.back_cross_px[0]) + 2.33 * noise(rng), 359.5};
    out.push_back(m);
  }
  return out;
}

TEST(AxisModel, MatchesTracedAndClosedFormPupilSwim) {
  for (double r : {0.0125, 0.035}) {
    for (double deg : {-20.0, -5.0, 0.5, 10.0, 25.0}) {
      const double theta = optics::deg_to_rad(deg), d1 = 1.0, d2 = 0.4;
      // A back cross on the gaze ray: then the overlap condition is exactly optics' pupil swim.
      const double u2 = axis_model::gaze_back_u(r, theta, d2);
      const double traced_dphi = optics::rad_to_deg(std::atan(u2) - std::atan(axis_model::traced_front_u(r, theta, u2, d1, d2)));
      const double eq1_dphi = optics::rad_to_deg(std::atan(u2) - std::atan(axis_model::eq1_front_u(r, theta, u2, d1, d2)));
      optics::PupilSwimInput in{d1, d2, r, {deg, 0.0}};
      EXPECT_NEAR(traced_dphi, optics::pupil_swim_traced(in)->dphi_x_deg, 1e-10) << r << " " << deg;
      EXPECT_NEAR(eq1_dphi, optics::pupil_swim_closed_form(in)->dphi_x_deg, 1e-10) << r << " " << deg;
      // The camera on the gaze ray sees the back cross at its centre.
      EXPECT_NEAR(axis_model::back_camera_u(r, theta, u2, d2), 0.0, 1e-12);
    }
  }
}

TEST(AxisModel, BackLayerAtInfinityStaysFinite) {
  const double r = 0.035, theta = optics::deg_to_rad(10.0);
  const double u2 = axis_model::gaze_back_u(r, theta, 0.0);
  EXPECT_NEAR(u2, std::tan(theta), 1e-15);
  const double u1 = axis_model::traced_front_u(r, theta, u2, 1.0, 0.0);
  optics::PupilSwimInput in{1.0, 0.0, r, {10.0, 0.0}};
  EXPECT_NEAR(optics::rad_to_deg(std::atan(u2) - std::atan(u1)), optics::pupil_swim_traced(in)->dphi_x_deg, 1e-10);
}

TEST(AxisFit, RecoversAxisAndStageOffsetWithStdDev) {
  const AxisGeometry g = paper_geometry();
  for (double r_true : {35.0, 12.5}) {
    const AxisParams truth{r_true, 0.7, -1.3};
    auto ms = synthesize(g, truth, {-15, -10, -5, 0, 5, 10, 15}, 0.02, 7);
    AxisFitOptions o;
    o.initial_axis_distance_mm = r_true == 35.0 ? 30.0 : 20.0;  // start off the truth
    auto rep = fit_axis(ms, g, o);
    ASSERT_TRUE(rep.ok()) << rep.status().to_string();
    const AxisFit& f = rep->traced;
    EXPECT_TRUE(f.converged);
    EXPECT_GT(f.axis_distance_mm.std_dev, 0.0);
    EXPECT_NEAR(f.axis_distance_mm.value, r_true, 4 * f.axis_distance_mm.std_dev + 1e-6);
    EXPECT_LT(f.axis_distance_mm.std_dev, 0.2);
    EXPECT_NEAR(f.stage_offset_deg.value, 0.7, 4 * f.stage_offset_deg.std_dev + 1e-6);
    EXPECT_NEAR(f.layer_offset_px.value, -1.3, 4 * f.layer_offset_px.std_dev + 1e-6);
    EXPECT_LT(f.residual_rms_px, 0.05);
    // Eq. 1 is close with the crosses on the nominal gaze ray.
    EXPECT_NEAR(rep->eq1.axis_distance_mm.value, r_true, 0.5);
    EXPECT_EQ(rep->residuals_traced_px.size(), ms.size());
  }
}

TEST(AxisFit, NoiseFreeFitIsExact) {
  const AxisGeometry g = paper_geometry();
  const AxisParams truth{33.0, -0.4, 0.6};
  auto rep = fit_axis(synthesize(g, truth, {-12, -6, 6, 12}, 0.0, 1), g, {});
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_NEAR(rep->traced.axis_distance_mm.value, 33.0, 1e-6);
  EXPECT_NEAR(rep->traced.stage_offset_deg.value, -0.4, 1e-8);
}

TEST(AxisFit, RefusesOneAngle) {
  const AxisGeometry g = paper_geometry();
  auto ms = synthesize(g, {}, {10.0, 10.0, 10.0}, 0.02, 3);
  auto rep = fit_axis(ms, g, {});
  ASSERT_FALSE(rep.ok());
  EXPECT_EQ(rep.status().code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(rep.status().message().find("at least 2 distinct stage angles"), std::string::npos) << rep.status().message();
  EXPECT_FALSE(check_observability({5.0}, g, {}).ok());
}

TEST(AxisFit, RefusesLayersAtTheSameDepth) {
  AxisGeometry g = paper_geometry();
  g.back.depth_d = g.front.depth_d;
  Status st = check_observability({-10, 0, 10}, g, {});
  EXPECT_EQ(st.code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(st.message().find("same depth"), std::string::npos) << st.message();
  auto rep = fit_axis(synthesize(paper_geometry(), {}, {-10, 0, 10}, 0.0, 1), g, {});
  EXPECT_NE(rep.status().message().find("same depth"), std::string::npos);
}

TEST(AxisFit, RefusesAnglesTooSmallForTheNoise) {
  const AxisGeometry g = paper_geometry();
  Status st = check_observability({-0.5, 0, 0.5}, g, {});
  EXPECT_EQ(st.code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(st.message().find("too small for the noise"), std::string::npos) << st.message();
  EXPECT_TRUE(check_observability({-15, -10, -5, 0, 5, 10, 15}, g, {}).ok());
  // After measuring: the same refusal from the fit's own covariance.
  auto rep = fit_axis(synthesize(g, {}, {-0.5, -0.25, 0, 0.25, 0.5}, 0.03, 5), g, {});
  ASSERT_FALSE(rep.ok());
  EXPECT_NE(rep.status().message().find("too small for the noise"), std::string::npos) << rep.status().message();
}

TEST(AxisFit, RefusesNonFiniteMeasurements) {
  const AxisGeometry g = paper_geometry();
  auto ms = synthesize(g, {}, {-10, 0, 10}, 0.0, 1);
  ms[1].front_cross_px[0] = std::nan("");
  EXPECT_EQ(fit_axis(ms, g, {}).status().code(), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace fro::calib
