// Pupil samples per layer and focus (issue 4, "Model only what a scene requires"): View::layer_samples
// in both models and the exact targets, ProblemSpec::pupil_samples_by_focus_layer, and the adaptive
// plan that sets it from the blur radius.
#include <gtest/gtest.h>

#include <cstring>

#include "solver/adaptive.h"
#include "solver/forward_model.h"
#include "solver/problem.h"
#include "solver/solve.h"
#include "solver/targets.h"
#include "test_util.h"

namespace fro::solver {
namespace {

const optics::ViewerModel kEye = optics::ViewerModel::paper_eye();

// Three gazes at three focal depths of the small spec; step weights keep the fovea's rows.
ModelSetup setup_of(const std::vector<View>& views, bool step) {
  const ProblemSpec spec = testing::small_spec();
  ModelSetup s;
  s.stack = spec.stack;
  s.retina = spec.retina;
  s.views = views;
  if (step) {
    const auto w = retinal_weights(spec.retina, WeightKind::kStep, {});
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0) s.kept_rows.push_back(static_cast<std::int32_t>(i));
  }
  return s;
}

std::vector<View> uniform_views(int per_side) {
  const ProblemSpec spec = testing::small_spec();
  std::vector<View> v;
  for (double f : spec.focal_depths_d)
    for (const auto& g : spec.gazes) v.push_back(eye_view(kEye, g, f, per_side));
  return v;
}

// Per focus, a different count on each layer: more on the layer farther from the focus.
std::vector<View> per_layer_views() {
  const ProblemSpec spec = testing::small_spec();  // layers at 1.6 D and 0.4 D
  std::vector<View> v;
  for (double f : spec.focal_depths_d)
    for (const auto& g : spec.gazes) {
      const std::vector<int> counts = f >= 1.0 ? std::vector<int>{2, 5} : std::vector<int>{5, 2};
      v.push_back(eye_view(kEye, g, f, counts));
    }
  return v;
}

std::unique_ptr<ForwardModel> build(ModelKind kind, ModelSetup s, bool precompute) {
  s.precompute_budget_bytes = precompute ? (std::uint64_t{1} << 30) : 0;
  auto P = make_forward_model(kind, std::move(s));
  EXPECT_TRUE(P.ok()) << P.status().to_string();
  return P.ok() ? std::move(P).value() : nullptr;
}

struct ModelCase {
  ModelKind kind;
  bool precompute;
  bool step;
};
// Named fields: gtest's default printer dumps the struct's bytes, padding included, which valgrind
// reports as uninitialised.
void PrintTo(const ModelCase& c, std::ostream* os) {
  *os << to_string(c.kind) << (c.precompute ? " precomputed" : " matrix-free") << (c.step ? " step" : " uniform");
}
std::string case_name(const ::testing::TestParamInfo<ModelCase>& info) {
  return to_string(info.param.kind) + (info.param.precompute ? "_precomputed" : "_free") + (info.param.step ? "_step" : "_uniform");
}
class PerLayerSamplesTest : public ::testing::TestWithParam<ModelCase> {};

TEST_P(PerLayerSamplesTest, LayerSamplesEqualToSamplesGiveTheSameBits) {
  const ModelCase c = GetParam();
  const ModelSetup plain = setup_of(uniform_views(3), c.step);
  ModelSetup spelled = plain;
  for (View& v : spelled.views) v.layer_samples.assign(spelled.stack.layers.size(), v.samples);
  const auto A = build(c.kind, plain, c.precompute), B = build(c.kind, spelled, c.precompute);
  ASSERT_TRUE(A && B);
  ASSERT_EQ(A->name(), B->name());
  ASSERT_EQ(A->rows(), B->rows());
  const std::vector<float> x = testing::random_vector(static_cast<size_t>(A->cols()), 3);
  const std::vector<float> y = testing::random_vector(static_cast<size_t>(A->rows()), 4);
  std::vector<float> ya(A->rows()), yb(A->rows()), xa(A->cols()), xb(A->cols());
  A->apply(x.data(), ya.data());
  B->apply(x.data(), yb.data());
  A->adjoint(y.data(), xa.data());
  B->adjoint(y.data(), xb.data());
  EXPECT_EQ(std::memcmp(ya.data(), yb.data(), ya.size() * sizeof(float)), 0);
  EXPECT_EQ(std::memcmp(xa.data(), xb.data(), xa.size() * sizeof(float)), 0);
}

// Layer j of a view averages over its own samples: the product equals, view by view, the sum over
// layers of a one-sampling model (samples = that layer's) applied to layer j alone.
TEST_P(PerLayerSamplesTest, EachLayerAveragesOverItsOwnSamples) {
  const ModelCase c = GetParam();
  const ModelSetup mixed = setup_of(per_layer_views(), c.step);
  const auto P = build(c.kind, mixed, c.precompute);
  ASSERT_TRUE(P);
  const std::vector<float> x = testing::random_vector(static_cast<size_t>(P->cols()), 5);
  const std::vector<float> y = testing::random_vector(static_cast<size_t>(P->rows()), 6);
  std::vector<float> px(P->rows()), pty(P->cols());
  P->apply(x.data(), px.data());
  P->adjoint(y.data(), pty.data());
  const std::int64_t R = P->rows_per_view();
  std::vector<double> want_pty(static_cast<size_t>(P->cols()), 0.0);
  for (int v = 0; v < P->num_views(); ++v) {
    std::vector<double> want(static_cast<size_t>(R), 0.0);
    for (int j = 0; j < P->num_layers(); ++j) {
      ModelSetup one = mixed;
      View view = mixed.views[static_cast<size_t>(v)];
      view.samples = view.samples_of_layer(static_cast<size_t>(j));
      view.layer_samples.clear();
      one.views = {view};
      const auto Q = build(c.kind, one, c.precompute);
      ASSERT_TRUE(Q);
      std::vector<float> xj(x.size(), 0.f), qy(static_cast<size_t>(R)), qty(x.size());
      std::copy(x.begin() + P->layer_offset(j), x.begin() + P->layer_offset(j + 1), xj.begin() + P->layer_offset(j));
      Q->apply(xj.data(), qy.data());
      for (std::int64_t r = 0; r < R; ++r) want[static_cast<size_t>(r)] += qy[static_cast<size_t>(r)];
      Q->adjoint(y.data() + P->view_offset(v), qty.data());
      for (std::int64_t i = P->layer_offset(j); i < P->layer_offset(j + 1); ++i) want_pty[static_cast<size_t>(i)] += qty[static_cast<size_t>(i)];
    }
    for (std::int64_t r = 0; r < R; ++r)
      ASSERT_NEAR(px[static_cast<size_t>(P->view_offset(v) + r)], want[static_cast<size_t>(r)], 2e-6 * (1 + std::abs(want[static_cast<size_t>(r)])))
          << "view " << v << " row " << r;
  }
  for (size_t i = 0; i < pty.size(); ++i) ASSERT_NEAR(pty[i], want_pty[i], 1e-5 * (1 + std::abs(want_pty[i]))) << "column " << i;
}

TEST_P(PerLayerSamplesTest, AdjointIsTheTranspose) {
  const ModelCase c = GetParam();
  const auto P = build(c.kind, setup_of(per_layer_views(), c.step), c.precompute);
  ASSERT_TRUE(P);
  const std::vector<float> x = testing::random_vector(static_cast<size_t>(P->cols()), 7);
  const std::vector<float> y = testing::random_vector(static_cast<size_t>(P->rows()), 8);
  std::vector<float> px(P->rows()), pty(P->cols());
  P->apply(x.data(), px.data());
  P->adjoint(y.data(), pty.data());
  double a = 0, b = 0;
  for (size_t i = 0; i < y.size(); ++i) a += static_cast<double>(px[i]) * y[i];
  for (size_t i = 0; i < x.size(); ++i) b += static_cast<double>(x[i]) * pty[i];
  EXPECT_LT(std::abs(a - b) / std::abs(a), 1e-5) << P->name();
}

INSTANTIATE_TEST_SUITE_P(Models, PerLayerSamplesTest,
                         ::testing::Values(ModelCase{ModelKind::kExact, true, false}, ModelCase{ModelKind::kExact, false, false},
                                           ModelCase{ModelKind::kExact, true, true}, ModelCase{ModelKind::kExact, false, true},
                                           ModelCase{ModelKind::kFast, false, false}, ModelCase{ModelKind::kFast, false, true}),
                         case_name);

TEST(PerLayerSamples, FewerSamplesOnALayerMakeASmallerExactModel) {
  ModelSetup all5 = setup_of(uniform_views(5), false), mixed = setup_of(per_layer_views(), false);
  const auto A = build(ModelKind::kExact, all5, true), B = build(ModelKind::kExact, mixed, true);
  ASSERT_TRUE(A && B);
  EXPECT_LT(B->memory_bytes(), A->memory_bytes());
  EXPECT_LT(estimate_model_bytes(ModelKind::kExact, mixed), estimate_model_bytes(ModelKind::kExact, all5));
  // The estimate before building stays an upper bound of what the matrix-free model holds.
  const auto free = build(ModelKind::kExact, mixed, false);
  ASSERT_TRUE(free);
  EXPECT_GE(estimate_model_bytes(ModelKind::kExact, mixed), free->memory_bytes());
}

TEST(PerLayerSamples, EyeViewWithOneCountIsThePlainView) {
  const View a = eye_view(kEye, {5, 0}, 1.0, 4), b = eye_view(kEye, {5, 0}, 1.0, std::vector<int>{4, 4});
  EXPECT_TRUE(b.layer_samples.empty());
  ASSERT_EQ(a.samples.size(), b.samples.size());
  const View c = eye_view(kEye, {5, 0}, 1.0, std::vector<int>{2, 5});
  ASSERT_EQ(c.layer_samples.size(), 2u);
  EXPECT_EQ(c.layer_samples[0].size(), optics::pupil_samples(kEye.pupil_radius_m, 2).size());
  EXPECT_EQ(c.layer_samples[1].size(), optics::pupil_samples(kEye.pupil_radius_m, 5).size());
  EXPECT_EQ(c.samples.size(), c.layer_samples[1].size());  // the largest
  EXPECT_EQ(&scene_samples(c), &c.layer_samples[1]);
}

TEST(PerLayerSamples, ModelRefusesBadLayerSamples) {
  ModelSetup s = setup_of(per_layer_views(), false);
  s.views[4].layer_samples.pop_back();
  auto P = make_forward_model(ModelKind::kExact, s);
  ASSERT_FALSE(P.ok());
  EXPECT_NE(P.status().message().find("view 4 layer_samples has 1 entries for 2 layers"), std::string::npos) << P.status().to_string();
  s = setup_of(per_layer_views(), false);
  s.views[2].layer_samples[1].clear();
  P = make_forward_model(ModelKind::kFast, s);
  ASSERT_FALSE(P.ok());
  EXPECT_NE(P.status().message().find("view 2 layer_samples[1] has no pupil samples"), std::string::npos) << P.status().to_string();
}

// The targets see the scene: a view with per-layer samples renders them with its largest sampling,
// whatever `samples` holds.
TEST(PerLayerSamples, ExactTargetsUseTheLargestPerLayerSampling) {
  const ProblemSpec spec = testing::small_spec();
  const Scene scene = testing::plane_scene(1.0);
  View fine = eye_view(kEye, {0, 0}, 0.4, 5);
  View mixed = eye_view(kEye, {0, 0}, 0.4, std::vector<int>{2, 5});
  mixed.samples = {{0.0, 0.0}};  // not what the targets take
  const std::vector<std::int32_t> pixels{0, 100, 16 * 64 + 32, 2047};
  std::vector<float> a(pixels.size()), b(pixels.size());
  const detail::PreparedScene prepared = detail::prepare_scene(scene, detail::rig_fov(spec.stack), 1);
  detail::render_scene_pixels(prepared, fine, spec.retina, pixels, a.data());
  detail::render_scene_pixels(prepared, mixed, spec.retina, pixels, b.data());
  EXPECT_EQ(a, b);
}

// ---------------------------------------------------------------------------------------------
// ProblemSpec.

ProblemSpec spec_with_counts() {
  ProblemSpec s = testing::small_spec();
  s.pupil_samples = 5;
  s.pupil_samples_by_focus_layer = {{5, 2}, {3, 3}, {2, 5}};
  return s;
}

TEST(PerLayerSamples, ProblemValidatesTheShapeAndTheCounts) {
  EXPECT_TRUE(validate(spec_with_counts()).ok()) << validate(spec_with_counts()).to_string();
  auto refused = [](ProblemSpec s, const std::string& want) {
    const Status st = validate(s);
    EXPECT_EQ(st.code(), ErrorCode::kInvalidArgument) << want;
    EXPECT_NE(st.message().find(want), std::string::npos) << st.to_string();
  };
  ProblemSpec s = spec_with_counts();
  s.pupil_samples_by_focus_layer.pop_back();
  refused(s, "pupil_samples_by_focus_layer: has 2 rows for 3 focal depths");
  s = spec_with_counts();
  s.pupil_samples_by_focus_layer[1] = {3};
  refused(s, "pupil_samples_by_focus_layer[1]: has 1 entries for 2 layers");
  s = spec_with_counts();
  s.pupil_samples_by_focus_layer[2][0] = 0;
  refused(s, "pupil_samples_by_focus_layer[2][0]: must be in [1, pupil_samples = 5], got 0");
  s = spec_with_counts();
  s.pupil_samples_by_focus_layer[0][1] = 6;
  refused(s, "pupil_samples_by_focus_layer[0][1]: must be in [1, pupil_samples = 5], got 6");
  s = spec_with_counts();
  s.focal_depths_d.clear();
  refused(s, "pupil_samples_by_focus_layer: needs explicit focal_depths_d");
}

TEST(PerLayerSamples, ProblemJsonRoundTripAndOldFiles) {
  const ProblemSpec s = spec_with_counts();
  const nlohmann::json j = to_json(s);
  auto back = problem_from_json(j, "solution.json");
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  EXPECT_EQ(back->pupil_samples_by_focus_layer, s.pupil_samples_by_focus_layer);
  EXPECT_EQ(layer_pupil_samples(*back, 2), (std::vector<int>{2, 5}));

  // A file from before the field: no key written, none needed, pupil_samples everywhere.
  ProblemSpec plain = testing::small_spec();
  const nlohmann::json old = to_json(plain);
  EXPECT_FALSE(old.contains("pupil_samples_by_focus_layer"));
  auto read_old = problem_from_json(old, "old.json");
  ASSERT_TRUE(read_old.ok()) << read_old.status().to_string();
  EXPECT_TRUE(read_old->pupil_samples_by_focus_layer.empty());
  EXPECT_EQ(layer_pupil_samples(*read_old, 1), (std::vector<int>{3, 3}));

  nlohmann::json bad = j;
  bad["pupil_samples_by_focus_layer"][1][0] = 2.5;
  auto r = problem_from_json(bad, "bad.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("bad.json: pupil_samples_by_focus_layer[1][0]: must be an integer in [1, 64], got 2.5"),
            std::string::npos)
      << r.status().to_string();
  bad = j;
  bad["pupil_samples_by_focus_layer"][0] = 3;
  r = problem_from_json(bad, "bad.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("pupil_samples_by_focus_layer[0]: must be an array"), std::string::npos) << r.status().to_string();
  bad = j;
  bad["pupil_samples_by_focus_layer"][2] = {2, 5, 5};
  r = problem_from_json(bad, "bad.json");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("pupil_samples_by_focus_layer[2]: has 3 entries for 2 layers"), std::string::npos)
      << r.status().to_string();
}

// The solver's views take the problem's row for their focal depth.
TEST(PerLayerSamples, SolverViewsCarryTheProblemsCounts) {
  const ProblemSpec s = spec_with_counts();
  auto solver = Solver::create(s, SolveOptions{});
  ASSERT_TRUE(solver.ok()) << solver.status().to_string();
  const ForwardModel* P = (*solver)->model();
  ASSERT_NE(P, nullptr);
  for (const View& v : P->setup().views) {
    size_t a = 0;
    while (s.focal_depths_d[a] != v.focus_d) ++a;
    const std::vector<int>& counts = s.pupil_samples_by_focus_layer[a];
    for (size_t j = 0; j < counts.size(); ++j)
      EXPECT_EQ(v.samples_of_layer(j).size(), optics::pupil_samples(s.eye.pupil_radius_m, counts[j]).size()) << "focus " << v.focus_d;
  }
}

// ---------------------------------------------------------------------------------------------
// The adaptive plan.

// Panels of the paper's pitch (the blur rule counts layer pixels), a small retina.
ProblemSpec paper_pitch_spec() {
  ProblemSpec s = testing::small_spec();  // layers at 1.6 D and 0.4 D
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {700, 350, 38.0, 19.0});
  s.pupil_samples = 11;
  s.weights = WeightKind::kStep;
  return s;
}

TEST(PerLayerSamples, AdaptivePlanGivesTheLayerAtTheFocusFewerSamples) {
  const ProblemSpec spec = paper_pitch_spec();
  for (AdaptiveOptions o : {AdaptiveOptions{}, auto_adaptive_options()}) {
    o.select_focal_depths = false;  // every focus, so both layers are once at the focus
    auto plan = plan_adaptive(testing::plane_scene(1.0, 176, 88), spec, SolveOptions{}, o);
    ASSERT_TRUE(plan.ok()) << plan.status().to_string();
    ASSERT_EQ(plan->focal_depths_d, spec.focal_depths_d);  // {0.4, 1.0, 1.6}
    ASSERT_EQ(plan->samples_needed.size(), 3u);
    const auto& at_far = plan->samples_needed[0];   // focus 0.4 D: on layer 1
    const auto& at_near = plan->samples_needed[2];  // focus 1.6 D: on layer 0
    EXPECT_LT(at_far[1], at_far[0]);
    EXPECT_LT(at_near[0], at_near[1]);
    EXPECT_EQ(at_far[1], std::max(1, o.min_pupil_samples));  // in focus: the floor
    EXPECT_EQ(plan->spec.pupil_samples_by_focus_layer, plan->samples_needed);
    int largest = 0;
    for (const auto& row : plan->samples_needed)
      for (int n : row) largest = std::max(largest, n);
    EXPECT_EQ(plan->spec.pupil_samples, largest);
    EXPECT_TRUE(validate(plan->spec).ok()) << validate(plan->spec).to_string();
    for (const std::string& l : plan->limits) EXPECT_EQ(l.find("pupil samples"), std::string::npos) << l;
    // The work counts each layer's samples: less than every layer at the largest count.
    const double grid = static_cast<double>(optics::pupil_samples(spec.eye.pupil_radius_m, largest).size());
    const double full = static_cast<double>(optics::pupil_samples(spec.eye.pupil_radius_m, spec.pupil_samples).size());
    EXPECT_LT(plan->work_ratio, grid / full * static_cast<double>(plan->rows) / static_cast<double>(plan->full_rows));
    EXPECT_EQ(plan->to_json()["pupil_samples_by_focus_layer"], nlohmann::json(plan->samples_needed));
  }
}

// Without the pupil-sample choice the problem's own rows stay, for the focal depths kept.
TEST(PerLayerSamples, AdaptivePlanKeepsTheProblemsRowsOfTheKeptDepths) {
  ProblemSpec spec = paper_pitch_spec();
  spec.pupil_samples_by_focus_layer = {{7, 2}, {5, 5}, {2, 7}};
  AdaptiveOptions o;
  o.select_pupil_samples = false;
  o.select_focal_depths = true;
  auto plan = plan_adaptive(testing::plane_scene(1.6, 176, 88), spec, SolveOptions{}, o);
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  ASSERT_EQ(plan->focal_depths_d, (std::vector<double>{1.6}));
  EXPECT_EQ(plan->spec.pupil_samples_by_focus_layer, (std::vector<std::vector<int>>{{2, 7}}));
  EXPECT_TRUE(validate(plan->spec).ok()) << validate(plan->spec).to_string();
  // With the choice, the need is capped by the problem's row for that depth.
  o.select_pupil_samples = true;
  auto chosen = plan_adaptive(testing::plane_scene(1.6, 176, 88), spec, SolveOptions{}, o);
  ASSERT_TRUE(chosen.ok()) << chosen.status().to_string();
  ASSERT_EQ(chosen->samples_needed.size(), 1u);
  EXPECT_LE(chosen->samples_needed[0][0], 2);
  EXPECT_LE(chosen->samples_needed[0][1], 7);
}

}  // namespace
}  // namespace fro::solver
