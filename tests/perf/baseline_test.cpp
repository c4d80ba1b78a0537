// The assembled-matrix baseline against cases small enough to compute by hand.
#include <cmath>

#include <gtest/gtest.h>

#include "solver/baseline/assembled_projection.h"
#include "solver/baseline/sart.h"

namespace fro::solver::baseline {
namespace {

// One layer, a pinhole eye looking straight ahead, one focus: the rays run along the chief
// directions, so a retina sampled like the layer hits every layer pixel centre exactly.
BaselineSpec pinhole_spec(int w, int h, double fov_x, double fov_y) {
  BaselineSpec s;
  s.stack = optics::LayerStack::with_depths({1.0}, {w, h, fov_x, fov_y});
  s.retina = {w, h, fov_x, fov_y};
  s.focal_depths_d = {1.0};
  s.gazes = {{0, 0}};
  s.pupil_samples_per_side = 1;
  s.weights = WeightModel::kUniform;
  return s;
}

TEST(BaselineAssembly, PinholeOnTheLayerGridIsTheIdentity) {
  for (LayerInterpolation interp : {LayerInterpolation::kNearest, LayerInterpolation::kBilinear}) {
    BaselineSpec s = pinhole_spec(7, 5, 20, 14);
    s.interpolation = interp;
    auto p = assemble_projection<double>(s);
    ASSERT_TRUE(p.ok()) << p.status().to_string();
    ASSERT_EQ(p->matrix.rows(), 35);
    ASSERT_EQ(p->matrix.cols(), 35);
    EXPECT_EQ(p->matrix.nonZeros(), 35);
    for (int r = 0; r < 35; ++r) EXPECT_NEAR(p->matrix.coeff(r, r), 1.0, 1e-12) << "row " << r;
  }
}

TEST(BaselineAssembly, RetinaBetweenTwoLayerPixelsSplitsBilinearly) {
  // A 2 x 1 layer and a 1 x 1 retina over the same field: the retinal centre u = 0 falls half way
  // between the layer's two pixel centres (cols 0 and 1).
  BaselineSpec s = pinhole_spec(2, 1, 20, 10);
  s.retina = {1, 1, 20, 10};
  auto p = assemble_projection<double>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  ASSERT_EQ(p->matrix.rows(), 1);
  EXPECT_NEAR(p->matrix.coeff(0, 0), 0.5, 1e-12);
  EXPECT_NEAR(p->matrix.coeff(0, 1), 0.5, 1e-12);
}

TEST(BaselineAssembly, FourPupilSamplesHalfAPixelOffGiveTheTentKernel) {
  // A 3 x 3 layer over 20 x 20 deg at d = 50 D, the eye focused at infinity (f = 0): a sample at
  // (sx, sy) hits the layer at tangent (u + sx d, v + sy d). A 2 x 2 grid puts the samples at
  // (+-rho/2, +-rho/2); with rho = pitch / d each lands on a pixel corner, a quarter to each of
  // four pixels. Averaged over the four samples: 1/4 centre, 1/8 edges, 1/16 corners.
  BaselineSpec s;
  const double fov = 20;
  s.stack = optics::LayerStack::with_depths({50.0}, {3, 3, fov, fov});
  s.retina = {1, 1, fov, fov};
  s.focal_depths_d = {0.0};
  s.gazes = {{0, 0}};
  s.weights = WeightModel::kUniform;
  s.pupil_samples_per_side = 2;
  const double pitch = 2 * std::tan(optics::deg_to_rad(fov / 2)) / 3;
  s.viewer.pupil_radius_m = pitch / 50.0;
  auto p = assemble_projection<double>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  EXPECT_EQ(p->summary.pupil_samples, 4);
  const double expected[3][3] = {{1 / 16., 1 / 8., 1 / 16.}, {1 / 8., 1 / 4., 1 / 8.}, {1 / 16., 1 / 8., 1 / 16.}};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(p->matrix.coeff(0, r * 3 + c), expected[r][c], 1e-9) << r << "," << c;
}

TEST(BaselineAssembly, RaysOffTheLayerAddNothing) {
  // A retina twice as wide as the layer: the outer retinal columns see no layer pixel.
  BaselineSpec s = pinhole_spec(4, 1, 20, 5);
  s.retina = {8, 1, 40, 5};
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  const Eigen::VectorXf sums = p->matrix * Eigen::VectorXf::Ones(p->matrix.cols());
  EXPECT_FLOAT_EQ(sums[0], 0.0f);
  EXPECT_FLOAT_EQ(sums[7], 0.0f);
  EXPECT_GT(sums[3], 0.99f);
}

TEST(BaselineAssembly, StepWeightsKeepOnlyTheFovea) {
  BaselineSpec s = pinhole_spec(60, 30, 38, 19);
  s.weights = WeightModel::kStep;
  s.fovea_radius_deg = 4.0;
  s.gazes = {{-5, 0}, {5, 0}};
  int inside = 0;
  for (int i = 0; i < 30; ++i)
    for (int j = 0; j < 60; ++j) {
      const double u = s.retina.u_of_col(j), v = s.retina.v_of_row(i);
      if (optics::rad_to_deg(std::atan(std::hypot(u, v))) <= 4.0) ++inside;
    }
  ASSERT_GT(inside, 0);
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  EXPECT_EQ(p->matrix.rows(), 2 * inside);
  for (float w : p->row_weights) EXPECT_EQ(w, 1.0f);
  EXPECT_EQ(p->rows.front().view, 0);
  EXPECT_EQ(p->rows.back().view, 1);
}

TEST(BaselineAssembly, AcuityWeightIsOneOnAxisAndFallsOff) {
  BaselineSpec s;
  s.weights = WeightModel::kAcuity;
  EXPECT_DOUBLE_EQ(row_weight(s, 0.0), 1.0);
  const double w10 = row_weight(s, 10.0);
  const double omega0 = 1.0 / 48.0;
  EXPECT_NEAR(w10, std::pow(omega0 / (omega0 + 0.0275 * 10.0), 2), 1e-15);
}

TEST(BaselineAssembly, EstimateAtStrideOneIsExact) {
  BaselineSpec s = pinhole_spec(40, 20, 38, 19);
  s.pupil_samples_per_side = 5;
  s.focal_depths_d = {0.4, 2.0};
  s.gazes = {{-10, 0}, {0, 0}, {10, 0}};
  auto e = estimate_size(s, 1);
  ASSERT_TRUE(e.ok()) << e.status().to_string();
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  EXPECT_EQ(e->rows, p->matrix.rows());
  EXPECT_EQ(e->entries, p->matrix.nonZeros());
  auto rough = estimate_size(s, 7);
  ASSERT_TRUE(rough.ok());
  EXPECT_NEAR(static_cast<double>(rough->entries), static_cast<double>(p->matrix.nonZeros()), 0.1 * p->matrix.nonZeros());
}

TEST(BaselineAssembly, RefusesAMatrixOverTheBudgetBeforeAllocating) {
  BaselineSpec s = pinhole_spec(40, 20, 38, 19);
  s.max_matrix_bytes = 1000;
  auto p = assemble_projection<float>(s);
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.status().code(), ErrorCode::kResourceExhausted);
  EXPECT_NE(p.status().message().find("max_matrix_bytes"), std::string::npos) << p.status().message();
}

TEST(BaselineAssembly, ValidationNamesTheField) {
  BaselineSpec s;
  s.focal_depths_d = {1.0, std::nan("")};
  Status st = validate(s);
  EXPECT_EQ(st.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(st.message().find("focal_depths_d[1]"), std::string::npos) << st.message();
  s = BaselineSpec{};
  s.gazes = {{0, 0}, {95, 0}};
  st = validate(s);
  EXPECT_EQ(st.code(), ErrorCode::kOutOfRange);
  EXPECT_NE(st.message().find("gazes[1]"), std::string::npos) << st.message();
  s = BaselineSpec{};
  s.pupil_samples_per_side = 0;
  EXPECT_NE(validate(s).message().find("pupil_samples_per_side"), std::string::npos);
}

TEST(BaselineSart, IdentityProblemIsSolvedInOneIterationAndClamped) {
  BaselineSpec s = pinhole_spec(4, 2, 20, 10);
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok());
  Eigen::VectorXf b(8);
  b << 0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f, 1.5f, -0.5f;
  Eigen::VectorXf l = Eigen::VectorXf::Constant(8, 0.5f);
  SartOptions o;
  o.iterations = 1;
  auto sum = sart_solve(*p, b, o, &l);
  ASSERT_TRUE(sum.ok()) << sum.status().to_string();
  for (int i = 0; i < 6; ++i) EXPECT_FLOAT_EQ(l[i], b[i]);
  EXPECT_FLOAT_EQ(l[6], 1.0f);
  EXPECT_FLOAT_EQ(l[7], 0.0f);
  ASSERT_EQ(sum->residual_rms.size(), 2u);
  EXPECT_GT(sum->residual_rms[0], sum->residual_rms[1]);
}

TEST(BaselineSart, ReducesTheResidualOnABlurredProblemAndRejectsBadOptions) {
  BaselineSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {40, 20, 38, 19});
  s.retina = {60, 30, 38, 19};
  s.pupil_samples_per_side = 5;
  s.weights = WeightModel::kUniform;
  s.focal_depths_d = {0.4, 1.0};
  s.gazes = {{0, 0}};
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  // A target made by the model itself from known layers: SART must approach it.
  Eigen::VectorXf truth(p->matrix.cols());
  for (Eigen::Index i = 0; i < truth.size(); ++i) truth[i] = 0.5f + 0.4f * std::sin(0.37f * static_cast<float>(i));
  const Eigen::VectorXf b = p->matrix * truth;
  Eigen::VectorXf l = Eigen::VectorXf::Constant(truth.size(), 0.5f);
  SartOptions o;
  o.iterations = 30;
  auto sum = sart_solve(*p, b, o, &l);
  ASSERT_TRUE(sum.ok());
  EXPECT_LT(sum->residual_rms.back(), 0.25 * sum->residual_rms.front());
  for (Eigen::Index i = 0; i < l.size(); ++i) ASSERT_TRUE(l[i] >= 0.0f && l[i] <= 1.0f);

  o.relaxation = 2.5;
  EXPECT_EQ(sart_solve(*p, b, o, &l).status().code(), ErrorCode::kInvalidArgument);
  o = SartOptions{};
  Eigen::VectorXf short_b(3);
  EXPECT_EQ(sart_solve(*p, short_b, o, &l).status().code(), ErrorCode::kInvalidArgument);
}

TEST(BaselineSart, PackAndRenderRoundTrip) {
  BaselineSpec s = pinhole_spec(6, 4, 20, 12);
  s.gazes = {{0, 0}, {0, 0}};
  auto p = assemble_projection<float>(s);
  ASSERT_TRUE(p.ok());
  cv::Mat layer(4, 6, CV_32FC3);
  cv::randu(layer, 0.0, 1.0);
  auto l = pack_layers<float>(s, {layer}, 2);
  ASSERT_TRUE(l.ok()) << l.status().to_string();
  const std::vector<cv::Mat> views = render_views(*p, s, *l);
  ASSERT_EQ(views.size(), 2u);
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_FLOAT_EQ(views[1].at<float>(i, j), layer.at<cv::Vec3f>(i, j)[2]);
  const std::vector<cv::Mat> back = unpack_layers(s, *l);
  EXPECT_FLOAT_EQ(back[0].at<float>(3, 5), layer.at<cv::Vec3f>(3, 5)[2]);
  auto b = gather_targets(*p, s, views, 0);
  ASSERT_TRUE(b.ok());
  EXPECT_FLOAT_EQ((*b)[0], layer.at<cv::Vec3f>(0, 0)[2]);
  EXPECT_FALSE(gather_targets(*p, s, {views[0]}, 0).ok());
  EXPECT_FALSE(pack_layers<float>(s, {layer}, 3).ok());
}

}  // namespace
}  // namespace fro::solver::baseline
