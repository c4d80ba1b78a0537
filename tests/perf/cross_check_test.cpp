// The assembled baseline (built from optics/ alone) against the solver's exact forward model: the
// same retinal images, to float precision, for layers that are not smooth.
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "solver/baseline/assembled_projection.h"
#include "solver/forward_model.h"

namespace fro::solver::baseline {
namespace {

BaselineSpec small_two_layer_spec() {
  BaselineSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 35, 38.0, 19.0});
  s.retina = {120, 60, 38.0, 19.0};
  s.focal_depths_d = {0.4, 0.75, 1.2};
  s.gazes = {{-15, 0}, {0, 0}, {10, 5}};
  s.pupil_samples_per_side = 5;
  s.weights = WeightModel::kUniform;
  return s;
}

std::unique_ptr<ForwardModel> exact_model_for(const BaselineSpec& s, std::uint64_t precompute_budget) {
  ModelSetup setup;
  setup.stack = s.stack;
  setup.retina = s.retina;
  for (int v = 0; v < view_count(s); ++v)
    setup.views.push_back(eye_view(s.viewer, view_gaze(s, v), view_focus_d(s, v), s.pupil_samples_per_side));
  setup.precompute_budget_bytes = precompute_budget;
  auto m = make_forward_model(ModelKind::kExact, std::move(setup));
  EXPECT_TRUE(m.ok()) << m.status().to_string();
  return m.ok() ? std::move(m).value() : nullptr;
}

void expect_same_retinal_images(std::uint64_t precompute_budget) {
  const BaselineSpec s = small_two_layer_spec();
  auto p = assemble_projection<double>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  auto model = exact_model_for(s, precompute_budget);
  ASSERT_NE(model, nullptr);
  ASSERT_EQ(model->cols(), p->matrix.cols());
  ASSERT_EQ(model->rows(), p->matrix.rows());  // uniform weights: every pixel of every view, in order

  // Random layers: every tap weight shows (smooth images would hide a shifted tap).
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> uni(0.f, 1.f);
  std::vector<float> x(static_cast<size_t>(model->cols()));
  for (float& v : x) v = uni(rng);
  std::vector<float> y(static_cast<size_t>(model->rows()));
  model->apply(x.data(), y.data());
  const Eigen::VectorXd xd = Eigen::Map<const Eigen::VectorXf>(x.data(), static_cast<Eigen::Index>(x.size())).cast<double>();
  const Eigen::VectorXd yb = p->matrix * xd;

  double worst = 0;
  Eigen::Index worst_row = 0;
  for (Eigen::Index r = 0; r < yb.size(); ++r) {
    const double d = std::abs(yb[r] - static_cast<double>(y[static_cast<size_t>(r)]));
    if (d > worst) worst = d, worst_row = r;
  }
  // Values are in [0, 2] (two layers); float rounding over ~50 taps is a few 1e-7 (measured 7.4e-7).
  EXPECT_LT(worst, 5e-6) << "row " << worst_row << " (view " << p->rows[static_cast<size_t>(worst_row)].view << ", pixel "
                         << p->rows[static_cast<size_t>(worst_row)].pixel << "): baseline " << yb[worst_row] << ", solver "
                         << y[static_cast<size_t>(worst_row)];
  EXPECT_GT(yb.maxCoeff(), 0.5);  // the comparison saw real light, not two black images
}

TEST(BaselineCrossCheck, SameRetinalImagesAsTheExactModelMatrixFree) { expect_same_retinal_images(0); }
TEST(BaselineCrossCheck, SameRetinalImagesAsTheExactModelPrecomputed) { expect_same_retinal_images(std::uint64_t{1} << 30); }

TEST(BaselineCrossCheck, SameAdjointAsTheExactModel) {
  const BaselineSpec s = small_two_layer_spec();
  auto p = assemble_projection<double>(s);
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  auto model = exact_model_for(s, std::uint64_t{1} << 30);
  ASSERT_NE(model, nullptr);
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> uni(0.f, 1.f);
  std::vector<float> y(static_cast<size_t>(model->rows()));
  for (float& v : y) v = uni(rng);
  std::vector<float> x(static_cast<size_t>(model->cols()));
  model->adjoint(y.data(), x.data());
  const Eigen::VectorXd yd = Eigen::Map<const Eigen::VectorXf>(y.data(), static_cast<Eigen::Index>(y.size())).cast<double>();
  const Eigen::VectorXd xb = p->matrix.transpose() * yd;
  double worst = 0;
  for (Eigen::Index c = 0; c < xb.size(); ++c)
    worst = std::max(worst, std::abs(xb[c] - x[static_cast<size_t>(c)]) / std::max(1.0, std::abs(xb[c])));
  EXPECT_LT(worst, 1e-5);
}

}  // namespace
}  // namespace fro::solver::baseline
