// The rays against optics/, and both models' adjoints: <P x, y> = <x, P^T y> to float precision.
#include <gtest/gtest.h>

#include <random>

#include "optics/layer_stack.h"
#include "solver/forward_model.h"
#include "solver/ray_geometry.h"
#include "test_util.h"

namespace fro::solver {
namespace {

TEST(RayGeometryTest, PlaneMapMatchesOpticsHelpers) {
  const optics::ViewerModel eye = optics::ViewerModel::paper_eye();
  const optics::ImageSampling retina{120, 60, 38, 19};
  const optics::Layer layer{0.4, {70, 35, 38, 19}};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 50; ++trial) {
    const optics::Gaze g{15 * u(rng), 8 * u(rng)};
    const double f = 1 + u(rng);
    const View v = eye_view(eye, g, f, 5);
    const optics::PupilSample s = v.samples[trial % v.samples.size()];
    const detail::PlaneMap pm = detail::make_plane_map(v, s, retina, layer.depth_d, layer.sampling);
    const double col = 60 + 50 * u(rng), row = 30 + 25 * u(rng);
    const optics::Ray ray =
        optics::retinal_ray(eye, v.rotation, v.pupil, retina.u_of_col(col), retina.v_of_row(row), f, s);
    optics::PixelCoord want;
    ASSERT_TRUE(optics::hit_layer_pixel(ray, layer, &want));
    double c, r;
    ASSERT_TRUE(pm.map(col, row, &c, &r));
    EXPECT_NEAR(c, want.col, 1e-9);
    EXPECT_NEAR(r, want.row, 1e-9);
  }
}

TEST(RayGeometryTest, BilinearTapStaysInsideOnePixelImages) {
  const detail::BilinearTap t = detail::bilinear_tap(0.2, -0.3, 1, 1);
  ASSERT_EQ(t.index, 0);
  const float img[1] = {0.7f};
  EXPECT_FLOAT_EQ(detail::sample_bilinear(img, t), 0.7f);
  EXPECT_EQ(detail::bilinear_tap(0.6, 0, 1, 1).index, -1);  // beyond the panel's edge
}

ModelSetup small_setup(int pupil_samples, bool step) {
  const ProblemSpec spec = testing::small_spec();
  ModelSetup s;
  s.stack = spec.stack;
  s.retina = spec.retina;
  for (double f : spec.focal_depths_d)
    for (const auto& g : spec.gazes) s.views.push_back(eye_view(spec.eye, g, f, pupil_samples));
  if (step) {
    const auto w = retinal_weights(spec.retina, WeightKind::kStep, {});
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0) s.kept_rows.push_back(static_cast<std::int32_t>(i));
  }
  return s;
}

double adjoint_mismatch(const ForwardModel& P) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<float> x(P.cols()), y(P.rows()), px(P.rows()), pty(P.cols());
  for (auto& v : x) v = u(rng);
  for (auto& v : y) v = u(rng);
  P.apply(x.data(), px.data());
  P.adjoint(y.data(), pty.data());
  double a = 0, b = 0;
  for (size_t i = 0; i < y.size(); ++i) a += static_cast<double>(px[i]) * y[i];
  for (size_t i = 0; i < x.size(); ++i) b += static_cast<double>(x[i]) * pty[i];
  return std::abs(a - b) / std::abs(a);
}

struct AdjointCase {
  ModelKind kind;
  bool precompute;
  bool step;
};
// Named fields: gtest's default printer dumps the struct's bytes, padding included, which valgrind
// reports as uninitialised.
void PrintTo(const AdjointCase& c, std::ostream* os) {
  *os << to_string(c.kind) << (c.precompute ? " precomputed" : " matrix-free") << (c.step ? " step" : " uniform");
}
class AdjointTest : public ::testing::TestWithParam<AdjointCase> {};

TEST_P(AdjointTest, InnerProductsAgree) {
  ModelSetup s = small_setup(3, GetParam().step);
  s.precompute_budget_bytes = GetParam().precompute ? (std::uint64_t{1} << 30) : 0;
  auto P = make_forward_model(GetParam().kind, s);
  ASSERT_TRUE(P.ok()) << P.status().to_string();
  EXPECT_LT(adjoint_mismatch(**P), 1e-5) << (*P)->name();
  EXPECT_GT((*P)->rows(), 0);
}

INSTANTIATE_TEST_SUITE_P(Models, AdjointTest,
                         ::testing::Values(AdjointCase{ModelKind::kExact, true, false}, AdjointCase{ModelKind::kExact, false, false},
                                           AdjointCase{ModelKind::kExact, true, true}, AdjointCase{ModelKind::kFast, false, false},
                                           AdjointCase{ModelKind::kFast, false, true}));

TEST(ForwardModelTest, PrecomputedAndMatrixFreeExactAgree) {
  ModelSetup a = small_setup(3, false), b = a;
  a.precompute_budget_bytes = std::uint64_t{1} << 30;
  b.precompute_budget_bytes = 0;
  auto pa = make_forward_model(ModelKind::kExact, a), pb = make_forward_model(ModelKind::kExact, b);
  ASSERT_TRUE(pa.ok() && pb.ok());
  EXPECT_NE((*pa)->name(), (*pb)->name());
  const cv::Mat t0 = testing::texture(64, 32, 1), t1 = testing::texture(64, 32, 2);
  std::vector<float> x(t0.ptr<float>(), t0.ptr<float>() + t0.total());
  x.insert(x.end(), t1.ptr<float>(), t1.ptr<float>() + t1.total());
  std::vector<float> ya((*pa)->rows()), yb((*pb)->rows());
  (*pa)->apply(x.data(), ya.data());
  (*pb)->apply(x.data(), yb.data());
  for (size_t i = 0; i < ya.size(); ++i) ASSERT_NEAR(ya[i], yb[i], 1e-5f) << i;

  // The adjoint, and both products over three interleaved channels (the precomputed rows' own
  // kernels). The last layer pixels are seen, so the windows that end at the last column (moved
  // back to stay inside x) are among those compared.
  std::vector<float> xa(x.size()), xb(x.size());
  (*pa)->adjoint(ya.data(), xa.data());
  (*pb)->adjoint(ya.data(), xb.data());
  for (size_t i = 0; i < xa.size(); ++i) ASSERT_NEAR(xa[i], xb[i], 1e-4f) << i;
  EXPECT_GT(xb.back(), 0.f) << "the last column must be seen";
  const int C = 3;
  std::vector<float> x3(x.size() * C), y3a(ya.size() * C), y3b(ya.size() * C), g3a(x3.size()), g3b(x3.size());
  for (size_t i = 0; i < x3.size(); ++i) x3[i] = x[i / C] * (1.f + 0.25f * static_cast<float>(i % C));
  (*pa)->apply_channels(x3.data(), y3a.data(), C);
  (*pb)->apply_channels(x3.data(), y3b.data(), C);
  for (size_t i = 0; i < y3a.size(); ++i) ASSERT_NEAR(y3a[i], y3b[i], 1e-5f) << i;
  (*pa)->adjoint_channels(y3a.data(), g3a.data(), C);
  (*pb)->adjoint_channels(y3a.data(), g3b.data(), C);
  for (size_t i = 0; i < g3a.size(); ++i) ASSERT_NEAR(g3a[i], g3b[i], 1e-4f) << i;
}

TEST(ForwardModelTest, RowsOfAConstantLayerSumToTheLayerCountInside) {
  // Each sample's hit reads one clamped bilinear value per layer: a row that sees both panels in
  // full sums to 2 on all-ones layers.
  ModelSetup s = small_setup(3, false);
  s.views = {eye_view(optics::ViewerModel::paper_eye(), {0, 0}, 1.0, 3)};
  auto P = make_forward_model(ModelKind::kExact, s);
  ASSERT_TRUE(P.ok());
  const auto rs = (*P)->row_sums();
  const int centre = 16 * 64 + 32;
  EXPECT_NEAR(rs[centre], 2.0f, 1e-5f);
}

TEST(ForwardModelTest, FastModelIsCloseToExactAtGazeZero) {
  ModelSetup s = small_setup(5, false);
  s.views = {eye_view(optics::ViewerModel::paper_eye(), {0, 0}, 1.0, 5)};
  auto E = make_forward_model(ModelKind::kExact, s), F = make_forward_model(ModelKind::kFast, s);
  ASSERT_TRUE(E.ok() && F.ok());
  const cv::Mat t0 = testing::texture(64, 32, 1), t1 = testing::texture(64, 32, 2);
  std::vector<float> x(t0.ptr<float>(), t0.ptr<float>() + t0.total());
  x.insert(x.end(), t1.ptr<float>(), t1.ptr<float>() + t1.total());
  std::vector<float> ye((*E)->rows()), yf((*F)->rows());
  (*E)->apply(x.data(), ye.data());
  (*F)->apply(x.data(), yf.data());
  double se = 0, ss = 0;
  for (size_t i = 0; i < ye.size(); ++i) se += (ye[i] - yf[i]) * (ye[i] - yf[i]), ss += ye[i] * ye[i];
  // Relative RMS error: the fast model blurs twice (kernel splat, then warp) where exact blurs once.
  EXPECT_LT(std::sqrt(se / ss), 0.08);
}

TEST(ForwardModelTest, RefusesBadSetups) {
  ModelSetup s = small_setup(3, false);
  s.kept_rows = {5, 3};
  EXPECT_EQ(make_forward_model(ModelKind::kExact, s).status().code(), ErrorCode::kInvalidArgument);
  s = small_setup(3, false);
  s.views.clear();
  EXPECT_EQ(make_forward_model(ModelKind::kFast, s).status().code(), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace fro::solver
