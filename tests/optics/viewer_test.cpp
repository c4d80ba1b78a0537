#include "optics/viewer.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include "optics/layer_stack.h"

namespace fro::optics {
namespace {

TEST(Sampling, TangentsRoundTripAndFollowTheConventions) {
  ImageSampling s{700, 350, 38.0, 19.0};
  // Column 0 is at the left (negative u), row 0 at the top (positive v).
  EXPECT_LT(s.u_of_col(0), 0);
  EXPECT_GT(s.v_of_row(0), 0);
  EXPECT_NEAR(s.u_of_col(349.5), 0.0, 1e-15);
  EXPECT_NEAR(s.col_of_u(s.u_of_col(123.0)), 123.0, 1e-9);
  EXPECT_NEAR(s.row_of_v(s.v_of_row(17.25)), 17.25, 1e-9);
  // The image edge (col -0.5) is at tan(fov/2).
  EXPECT_NEAR(s.u_of_col(-0.5), -std::tan(deg_to_rad(19.0)), 1e-12);
  EXPECT_NEAR(s.nominal_cpd_x(), 9.2105, 1e-4);
}

TEST(Sampling, ValidationNamesTheImage) {
  EXPECT_FALSE(validate(ImageSampling{0, 350, 38, 19}, "retina").ok());
  EXPECT_NE(validate(ImageSampling{10, 10, 180, 19}, "retina").message().find("retina"), std::string::npos);
  EXPECT_TRUE(validate(ImageSampling{1, 1, 1, 1}, "one pixel").ok());
}

TEST(Gaze, PositiveAnglesLookRightAndUp) {
  Vec3 right = gaze_rotation({30, 0}) * Vec3(0, 0, 1);
  EXPECT_GT(right.x(), 0.49);
  Vec3 up = gaze_rotation({0, 30}) * Vec3(0, 0, 1);
  EXPECT_GT(up.y(), 0.49);
  // Second turn is about the turned x axis: x axis stays horizontal.
  Mat3 R = gaze_rotation({20, 10});
  EXPECT_NEAR(R.col(0).y(), 0.0, 1e-15);
  EXPECT_NEAR((R.transpose() * R - Mat3::Identity()).norm(), 0.0, 1e-14);
}

TEST(Gaze, PupilTurnsAboutTheCentreBehindIt) {
  ViewerModel eye = ViewerModel::paper_eye();
  EXPECT_NEAR(pupil_centre(eye, {0, 0}).norm(), 0.0, 1e-15);
  Vec3 p = pupil_centre(eye, {90 - 1e-9, 0});
  EXPECT_NEAR(p.x(), eye.axis_distance_m, 1e-12);
  EXPECT_NEAR(p.z(), -eye.axis_distance_m, 1e-9);
}

TEST(Gaze, RefusesNinetyDegreesAndNaN) {
  EXPECT_TRUE(validate(Gaze{89.9, -89.9}).ok());
  EXPECT_EQ(validate(Gaze{90, 0}).code(), ErrorCode::kOutOfRange);
  EXPECT_EQ(validate(Gaze{0, -120}).code(), ErrorCode::kOutOfRange);
  Status nan = validate(Gaze{std::nan(""), 0});
  EXPECT_EQ(nan.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(nan.message().find("theta_x_deg"), std::string::npos);
}

TEST(PupilSamples, GridClippedToDisk) {
  EXPECT_EQ(pupil_samples(0.004, 1).size(), 1u);
  EXPECT_EQ(pupil_samples(0.0, 11).size(), 1u);  // a pinhole
  auto s = pupil_samples(0.004, 11);
  EXPECT_EQ(s.size(), 97u);  // cell centres of an 11 x 11 grid inside the inscribed disk
  for (auto p : s) EXPECT_LE(p.sx * p.sx + p.sy * p.sy, 0.004 * 0.004 * (1 + 1e-9));
}

TEST(Rays, AllPupilSamplesMeetAtTheConjugatePoint) {
  ViewerModel eye = ViewerModel::paper_eye();
  Gaze g{10, -5};
  Mat3 R = gaze_rotation(g);
  Vec3 P = pupil_centre(eye, g);
  const double f = 1.25, u = 0.1, v = -0.05;
  Vec3 F = P + (1.0 / f) * (R * Vec3(u, v, 1));
  for (auto s : pupil_samples(eye.pupil_radius_m, 5)) {
    Ray r = retinal_ray(eye, R, P, u, v, f, s);
    Vec3 to_f = F - r.origin;
    EXPECT_NEAR(to_f.cross(r.direction).norm() / (to_f.norm() * r.direction.norm()), 0.0, 1e-12);
  }
}

TEST(Rays, FocusAtInfinityGivesParallelRays) {
  ViewerModel eye = ViewerModel::paper_eye();
  Mat3 R = gaze_rotation({0, 0});
  Ray a = retinal_ray(eye, R, Vec3::Zero(), 0.1, 0.0, 0.0, {0.003, 0});
  Ray b = retinal_ray(eye, R, Vec3::Zero(), 0.1, 0.0, 0.0, {-0.003, 0.001});
  EXPECT_NEAR((a.direction - b.direction).norm(), 0.0, 1e-15);
}

TEST(HitPlane, LimitAtInfinityIsTheDirection) {
  Ray r{Vec3(0.002, -0.001, 0.0005), Vec3(0.2, 0.1, 1.0)};
  Tangent at_inf, far;
  ASSERT_TRUE(hit_plane(r, 0.0, &at_inf));
  ASSERT_TRUE(hit_plane(r, 1e-9, &far));
  EXPECT_DOUBLE_EQ(at_inf.u, 0.2);
  EXPECT_NEAR(far.u, 0.2, 1e-9);
  // At 1 D the hit is the plane point z = 1 m.
  Tangent one;
  ASSERT_TRUE(hit_plane(r, 1.0, &one));
  const double t = (1.0 - r.origin.z()) / r.direction.z();
  EXPECT_NEAR(one.u, r.origin.x() + t * r.direction.x(), 1e-15);
  // A ray travelling away never hits.
  EXPECT_FALSE(hit_plane(Ray{Vec3::Zero(), Vec3(1, 0, -0.1)}, 1.0, &one));
}

TEST(LayerStack, ValidatesDepthsByLayer) {
  EXPECT_TRUE(validate(LayerStack::paper_system2()).ok());
  EXPECT_TRUE(validate(LayerStack::with_depths({0.0, 1.0})).ok());  // a layer at infinity
  Status s = validate(LayerStack::with_depths({1.0, -0.4}));
  EXPECT_NE(s.message().find("layer 1"), std::string::npos);
  EXPECT_FALSE(validate(LayerStack::with_depths({std::nan("")})).ok());
  EXPECT_FALSE(validate(LayerStack{}).ok());
}

TEST(LayerStack, ChiefRayOfThePixelCentreHitsThatPixel) {
  Layer layer{1.0, {700, 350, 38, 19}};
  ImageSampling retina{1200, 600, 38, 19};
  Mat3 R = gaze_rotation({0, 0});
  for (auto [col, row] : {std::pair{0.0, 0.0}, {349.5, 174.5}, {699.0, 349.0}}) {
    double u = layer.sampling.u_of_col(col), v = layer.sampling.v_of_row(row);
    Ray ray = retinal_ray(ViewerModel::paper_eye(), R, Vec3::Zero(), u, v, 1.0, {0, 0});
    PixelCoord px;
    ASSERT_TRUE(hit_layer_pixel(ray, layer, &px));
    EXPECT_NEAR(px.col, col, 1e-9);
    EXPECT_NEAR(px.row, row, 1e-9);
  }
  (void)retina;
}

}  // namespace
}  // namespace fro::optics
