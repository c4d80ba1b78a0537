// --adaptive: what it chooses to model for scenes whose answer is known.
#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "solver/adaptive.h"
#include "solver/baseline/bench_scenes.h"

namespace fro::solver {
namespace {

using baseline::SceneGeometry;

// Scenes at a quarter of the panel resolution: what is tested here does not depend on it.
SceneGeometry small() { return SceneGeometry{176, 88, {38.0, 19.0}, false, 1}; }

ProblemSpec paper_spec() {
  ProblemSpec s;
  s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
  return s;
}

TEST(Adaptive, HistogramOfOnePlaneIsOneFullBin) {
  const Scene s = baseline::single_plane(small(), 0.7);
  const DepthHistogram h = visible_depth_histogram(s, optics::LayerStack::paper_system2());
  ASSERT_EQ(h.depth_d.size(), 1u);
  EXPECT_DOUBLE_EQ(h.depth_d[0], 0.7);
  EXPECT_NEAR(h.fraction[0], 1.0, 1e-9);
  EXPECT_NEAR(h.covered, 1.0, 1e-9);
}

TEST(Adaptive, ObjectOnBlackCoversItsShareOfTheField) {
  auto s = baseline::object_on_black(small(), 0.7, 0.10);
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  const DepthHistogram h = visible_depth_histogram(*s, optics::LayerStack::paper_system2());
  EXPECT_NEAR(h.covered, 0.10, 0.01);
}

TEST(Adaptive, FocalDepthsOnlyWhereTheSceneHasContent) {
  auto plan = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{});
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  ASSERT_EQ(plan->focal_depths_d.size(), 1u);
  EXPECT_DOUBLE_EQ(plan->focal_depths_d[0], 0.7);
  EXPECT_EQ(plan->spec.focal_depths_d, plan->focal_depths_d);

  // A near-and-far scene keeps the cells that hold its two planes, and no other.
  SceneGeometry g = small();
  Scene two = baseline::single_plane(g, 0.4);
  auto near = baseline::object_on_black(g, 1.0, 0.3);
  ASSERT_TRUE(near.ok());
  two.planes.push_back(near->planes[0]);
  auto plan2 = plan_adaptive(two, paper_spec(), SolveOptions{});
  ASSERT_TRUE(plan2.ok()) << plan2.status().to_string();
  EXPECT_EQ(plan2->focal_depths_d, (std::vector<double>{0.4, 1.0}));
  EXPECT_NEAR(plan2->focal_content_fraction[4], 0.3, 0.02);  // the near disk covers 30 % of what is seen
}

TEST(Adaptive, PupilSamplesFollowTheBlurRadius) {
  const optics::Layer layer{1.0, {700, 350, 38.0, 19.0}};
  const optics::ViewerModel eye = optics::ViewerModel::paper_eye();
  // 4 mm * 0.6 D = 2.4 mrad over a pitch of 2 tan(19 deg) / 700 = 0.984 mrad: 2.44 px.
  const double b = blur_radius_layer_px(eye, layer, 0.4);
  EXPECT_NEAR(b, 0.0024 / (2 * std::tan(optics::deg_to_rad(19.0)) / 700), 1e-9);
  EXPECT_EQ(pupil_samples_for_blur(b, 1.0, 11), 5);
  EXPECT_EQ(pupil_samples_for_blur(blur_radius_layer_px(eye, layer, 1.0), 1.0, 11), 1);  // in focus: a pinhole suffices
  EXPECT_EQ(pupil_samples_for_blur(100.0, 1.0, 11), 11);                                 // never more than asked

  auto plan = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{});
  ASSERT_TRUE(plan.ok());
  // Focus 0.7 against layers at 1.0 and 0.4: 0.3 D of blur on both, 1.22 px, 3 samples per side.
  ASSERT_EQ(plan->samples_needed.size(), 1u);
  EXPECT_EQ(plan->samples_needed[0], (std::vector<int>{3, 3}));
  EXPECT_EQ(plan->spec.pupil_samples, 3);
  EXPECT_LT(plan->work_ratio, 0.1);
}

TEST(Adaptive, ViewsWhoseFoveaIsEmptyAreSkipped) {
  auto s = baseline::object_on_black(small(), 0.7, 0.10);
  ASSERT_TRUE(s.ok());
  auto plan = plan_adaptive(*s, paper_spec(), SolveOptions{});
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  // The disk has a radius of about 4.8 deg at the centre; a 4 deg fovea at 15 deg sees none of it.
  std::vector<double> kept;
  for (const auto& g : plan->gazes) kept.push_back(g.theta_x_deg);
  EXPECT_EQ(kept, (std::vector<double>{-10, -5, 0, 5, 10}));
  EXPECT_EQ(plan->candidate_gazes.size(), 7u);

  // Uniform weights see the whole retina: nothing is skipped.
  ProblemSpec uniform = paper_spec();
  uniform.weights = WeightKind::kUniform;
  auto plan_u = plan_adaptive(*s, uniform, SolveOptions{});
  ASSERT_TRUE(plan_u.ok());
  EXPECT_EQ(plan_u->gazes.size(), 7u);
}

// Empty tiles inside a view: the plan asks the solve for a block of the lit rows (lossless; the
// fast model with SART takes it), and names the limit where the solve can't.
TEST(Adaptive, EmptyTilesAreLeftToTheSolvesBlockOfLitRows) {
  auto s = baseline::object_on_black(small(), 0.7, 0.10);
  ASSERT_TRUE(s.ok());
  SolveOptions fast;
  fast.model = ModelKind::kFast;
  auto plan = plan_adaptive(*s, paper_spec(), fast);
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  EXPECT_TRUE(plan->options.skip_empty);
  EXPECT_EQ(plan->to_json()["skip_empty_tiles"], true);
  for (const std::string& l : plan->limits) EXPECT_EQ(l.find("empty tiles"), std::string::npos) << l;
  // The exact model has no block products: the plan says so.
  auto exact = plan_adaptive(*s, paper_spec(), SolveOptions{});
  ASSERT_TRUE(exact.ok());
  EXPECT_TRUE(std::any_of(exact->limits.begin(), exact->limits.end(), [](const std::string& l) { return l.find("empty tiles") != std::string::npos; }));
  // Without the choice, nothing is asked.
  AdaptiveOptions off;
  off.skip_empty_tiles = false;
  auto without = plan_adaptive(*s, paper_spec(), fast, off);
  ASSERT_TRUE(without.ok());
  EXPECT_FALSE(without->options.skip_empty);
}

TEST(Adaptive, ASceneUnderTheCoverageThresholdKeepsFocalDepthsAndSampling) {
  auto s = baseline::object_on_black(small(), 0.7, 0.10);
  ASSERT_TRUE(s.ok());
  AdaptiveOptions o;
  o.min_covered_for_scene_choices = 0.5;  // fro solve's auto
  auto plan = plan_adaptive(*s, paper_spec(), SolveOptions{}, o);
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  EXPECT_EQ(plan->focal_depths_d.size(), plan->candidate_focal_d.size());
  EXPECT_EQ(plan->pupil_samples, paper_spec().pupil_samples);
  EXPECT_EQ(plan->gazes.size(), 5u);  // the empty views are still skipped
  ASSERT_EQ(plan->notes.size(), 1u);
  EXPECT_NE(plan->notes[0].find("covers"), std::string::npos) << plan->notes[0];
  // A full-field scene is above the threshold: the choices apply.
  auto full = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{}, o);
  ASSERT_TRUE(full.ok());
  EXPECT_EQ(full->focal_depths_d.size(), 1u);
  EXPECT_TRUE(full->notes.empty());
  o.min_covered_for_scene_choices = 1.5;
  EXPECT_EQ(validate(o).code(), ErrorCode::kInvalidArgument);
}

// fro solve's default: every focal depth stays (fitting only the content's depth lost up to 6 dB,
// docs/PERFORMANCE.md), the other choices still apply.
TEST(Adaptive, AutoKeepsEveryFocalDepthAndStillChoosesTheSampling) {
  const AdaptiveOptions o = auto_adaptive_options();
  auto plan = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{}, o);
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  EXPECT_EQ(plan->focal_depths_d, plan->candidate_focal_d);
  EXPECT_EQ(plan->focal_depths_d.size(), paper_spec().focal_depths_d.size());
  EXPECT_LT(plan->pupil_samples, paper_spec().pupil_samples);
  EXPECT_EQ(plan->channels, 3);
  // The same options with the focal choice switched on drop the empty focal depths.
  AdaptiveOptions on = o;
  on.select_focal_depths = true;
  auto chosen = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{}, on);
  ASSERT_TRUE(chosen.ok());
  EXPECT_EQ(chosen->focal_depths_d.size(), 1u);
  // With the fast model, auto keeps the full pupil sampling (it would cost nothing and lose quality).
  SolveOptions fast;
  fast.model = ModelKind::kFast;
  auto fast_plan = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), fast, o);
  ASSERT_TRUE(fast_plan.ok());
  EXPECT_EQ(fast_plan->pupil_samples, paper_spec().pupil_samples);
  EXPECT_TRUE(fast_plan->spec.pupil_samples_by_focus_layer.empty());
  EXPECT_TRUE(std::any_of(fast_plan->notes.begin(), fast_plan->notes.end(), [](const std::string& n) { return n.find("fast model") != std::string::npos; }));
}

TEST(Adaptive, RowFloorDropsTheLightestRowsUpToTheirShare) {
  double share = -1;
  // 0.1 + 0.1 = 0.2 fits in 25 % of 1.0; adding 0.2 would not: rows under 0.2 leave.
  EXPECT_FLOAT_EQ(row_floor_for_weight_share({0.6f, 0.1f, 0.2f, 0.1f, 0.f}, 0.25, &share), 0.2f);
  EXPECT_NEAR(share, 0.2, 1e-6);
  // Ties stay together: the second 0.1 would push the share over, so no row leaves.
  EXPECT_FLOAT_EQ(row_floor_for_weight_share({0.1f, 0.1f, 0.8f}, 0.15, &share), 0.1f);
  EXPECT_EQ(share, 0.0);
  EXPECT_EQ(row_floor_for_weight_share({0.1f, 0.9f}, 0.05, &share), 0.f);  // not even the lightest fits
  EXPECT_EQ(row_floor_for_weight_share({0.1f, 0.9f}, 0.0), 0.f);
}

ProblemSpec small_solve_spec(WeightKind weights) {
  ProblemSpec spec;
  spec.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 36, 38.0, 19.0});
  spec.retina = {120, 60, 38.0, 19.0};
  spec.gazes = {{0, 0}};
  spec.focal_depths_d = {0.7};
  spec.pupil_samples = 3;
  spec.weights = weights;
  return spec;
}

// Acuity weights: auto drops the rows that together carry at most its share of the weight, and the
// solver's model drops them with it; step weights get no floor (their zeros leave already).
TEST(Adaptive, AutoPicksARowFloorForAcuityWeightsAndTheSolveDropsThoseRows) {
  const AdaptiveOptions o = auto_adaptive_options();
  ASSERT_GT(o.max_dropped_weight_share, 0.0);
  const Scene scene = baseline::single_plane(SceneGeometry{70, 36, {38.0, 19.0}, false, 1}, 0.7);
  SolveOptions so;
  so.model = ModelKind::kFast;
  const ProblemSpec acuity = small_solve_spec(WeightKind::kAcuity);
  auto plan = plan_adaptive(scene, acuity, so, o);
  ASSERT_TRUE(plan.ok()) << plan.status().to_string();
  EXPECT_GT(plan->min_row_weight, 0.0);
  EXPECT_EQ(plan->spec.weight_params.min_row_weight, plan->min_row_weight);
  EXPECT_GT(plan->dropped_weight_share, 0.0);
  EXPECT_LE(plan->dropped_weight_share, o.max_dropped_weight_share);
  EXPECT_LT(plan->rows, plan->full_rows);
  EXPECT_EQ(plan->to_json().at("min_row_weight").get<double>(), plan->min_row_weight);
  for (const std::string& l : plan->limits) EXPECT_EQ(l.find("rows:"), std::string::npos) << l;

  auto full_solver = Solver::create(acuity, so);
  auto plan_solver = Solver::create(plan->spec, so);
  ASSERT_TRUE(full_solver.ok() && plan_solver.ok());
  const std::int64_t full_rows = (*full_solver)->model()->rows_per_view();
  const std::int64_t kept = (*plan_solver)->model()->rows_per_view();
  EXPECT_EQ(full_rows, acuity.retina.pixel_count());
  EXPECT_EQ(kept, plan->rows);  // one view
  const std::vector<float> w = retinal_weights(acuity.retina, acuity.weights, acuity.weight_params);
  EXPECT_EQ(kept, std::count_if(w.begin(), w.end(), [&](float x) { return x >= plan->min_row_weight; }));

  // A floor the problem sets itself is kept.
  ProblemSpec own = acuity;
  own.weight_params.min_row_weight = 0.02;
  auto kept_own = plan_adaptive(scene, own, so, o);
  ASSERT_TRUE(kept_own.ok());
  EXPECT_EQ(kept_own->min_row_weight, 0.02);

  auto step = plan_adaptive(scene, small_solve_spec(WeightKind::kStep), so, o);
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->min_row_weight, 0.0);
  EXPECT_EQ(step->spec.weight_params.min_row_weight, 0.0);
  EXPECT_EQ(step->dropped_weight_share, 0.0);
}

TEST(Adaptive, GreySceneIsOneChannel) {
  SceneGeometry g = small();
  g.grey = true;
  auto plan = plan_adaptive(baseline::single_plane(g, 0.7), paper_spec(), SolveOptions{});
  ASSERT_TRUE(plan.ok());
  EXPECT_EQ(plan->channels, 1);
  auto colour = plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{});
  ASSERT_TRUE(colour.ok());
  EXPECT_EQ(colour->channels, 3);
}

TEST(Adaptive, ChangedFractionOfASequence) {
  auto seq = baseline::small_change_sequence(small(), 0.7, 0.05, 3);
  ASSERT_TRUE(seq.ok()) << seq.status().to_string();
  const double f = scene_changed_fraction((*seq)[0], (*seq)[1]);
  EXPECT_GT(f, 0.03);
  EXPECT_LE(f, 0.051);
  EXPECT_EQ(scene_changed_fraction((*seq)[1], (*seq)[1]), 0.0);
  EXPECT_EQ(scene_changed_fraction((*seq)[1], baseline::single_plane(small(), 0.4)), 1.0);
}

// The streams' small problem: 70x36 layers, a 120x60 retina, 3 gazes x 2 focal depths.
ProblemSpec stream_spec() {
  ProblemSpec spec;
  spec.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 36, 38.0, 19.0});
  spec.retina = {120, 60, 38.0, 19.0};
  spec.gazes = ProblemSpec::horizontal_gazes(-10, 10, 10);
  spec.focal_depths_d = {0.4, 1.0};
  spec.pupil_samples = 3;
  return spec;
}

TEST(Adaptive, StreamReusesAnUnchangedFrame) {
  ProblemSpec spec = stream_spec();
  spec.weight_params.fovea_half_angle_deg = 8.0;
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.iterations = 3;
  auto stream = AdaptiveStream::create(spec, o);
  ASSERT_TRUE(stream.ok()) << stream.status().to_string();
  SceneGeometry g{70, 36, {38.0, 19.0}, true, 5};
  auto seq = baseline::small_change_sequence(g, 0.7, 0.1, 2);
  ASSERT_TRUE(seq.ok());
  auto f0 = (*stream)->next((*seq)[0]);
  ASSERT_TRUE(f0.ok()) << f0.status().to_string();
  EXPECT_FALSE(f0->reused);
  auto f1 = (*stream)->next((*seq)[0]);
  ASSERT_TRUE(f1.ok());
  EXPECT_TRUE(f1->reused);
  EXPECT_EQ(f1->changed_fraction, 0.0);
  auto f2 = (*stream)->next((*seq)[1]);
  ASSERT_TRUE(f2.ok());
  EXPECT_FALSE(f2->reused);
  EXPECT_GT(f2->changed_fraction, 0.0);
  EXPECT_EQ(f2->summary.start, "warm");
}

TEST(Adaptive, StreamWithFastTargetsSkipsAChangeNoFoveaSees) {
  ProblemSpec spec = stream_spec();
  spec.weights = WeightKind::kStep;  // the foveas' rows only (4 deg around each gaze)
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.targets = TargetKind::kFast;
  o.iterations = 3;
  auto stream = AdaptiveStream::create(spec, o);
  ASSERT_TRUE(stream.ok()) << stream.status().to_string();
  const Scene base = baseline::single_plane(SceneGeometry{70, 36, {38.0, 19.0}, true, 5}, 0.7);
  Scene corner = base, centre = base;
  corner.planes[0].color = base.planes[0].color.clone();
  corner.planes[0].color(cv::Rect(0, 0, 3, 3)).setTo(0.99);  // top-left corner: (-19, 9.5) deg, no fovea's
  centre.planes[0].color = corner.planes[0].color.clone();
  centre.planes[0].color(cv::Rect(34, 17, 3, 3)).setTo(0.99);  // the centre: gaze 0's fovea
  auto f0 = (*stream)->next(base);
  ASSERT_TRUE(f0.ok()) << f0.status().to_string();
  EXPECT_FALSE(f0->reused);
  EXPECT_TRUE(f0->targets_tracked);
  EXPECT_TRUE(f0->targets.full);
  auto f1 = (*stream)->next(corner);
  ASSERT_TRUE(f1.ok()) << f1.status().to_string();
  EXPECT_GT(f1->changed_fraction, 0.0);
  EXPECT_TRUE(f1->reused);  // the scene changed, its targets did not
  EXPECT_EQ(f1->targets.rows_rendered, 0);
  auto f2 = (*stream)->next(centre);
  ASSERT_TRUE(f2.ok()) << f2.status().to_string();
  EXPECT_FALSE(f2->reused);
  EXPECT_FALSE(f2->targets.full);
  EXPECT_GT(f2->targets.tiles_rendered, 0);
  EXPECT_LT(f2->targets.tile_fraction(), 0.5);
  EXPECT_EQ(f2->summary.start, "warm");
}

bool same_bits(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].size() != b[i].size() || a[i].type() != b[i].type() || cv::norm(a[i], b[i], cv::NORM_INF) != 0) return false;
  return true;
}

// The stream renders each frame's targets once: the solver's renderer looks (render_targets) and
// its solve uses what it rendered. The layers are those of a solver that renders inside solve().
TEST(Adaptive, ASolveOfTargetsRenderedBeforehandGivesTheSameLayers) {
  ProblemSpec spec = stream_spec();
  spec.weights = WeightKind::kStep;
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.targets = TargetKind::kFast;
  o.iterations = 3;
  auto looked = Solver::create(spec, o), plain = Solver::create(spec, o);
  ASSERT_TRUE(looked.ok() && plain.ok());
  SceneGeometry g{70, 36, {38.0, 19.0}, true, 5};
  auto seq = baseline::small_change_sequence(g, 0.7, 0.1, 3);
  ASSERT_TRUE(seq.ok());
  std::vector<cv::Mat> a, b;
  for (const Scene& s : *seq) {
    auto report = (*looked)->render_targets(s);
    ASSERT_TRUE(report.ok()) << report.status().to_string();
    auto ra = (*looked)->solve(s, a.empty() ? nullptr : &a, /*targets_rendered=*/true);
    auto rb = (*plain)->solve(s, b.empty() ? nullptr : &b);
    ASSERT_TRUE(ra.ok() && rb.ok()) << ra.status().to_string() << rb.status().to_string();
    EXPECT_EQ(ra->summary.targets_tile_fraction, report->full ? 1.0 : report->tile_fraction());
    a = ra->layers, b = rb->layers;
    EXPECT_TRUE(same_bits(a, b)) << "frame " << (&s - seq->data());
  }
  // What render_targets left is good for one solve: the next one must render again, and says so.
  auto again = (*looked)->solve(seq->back(), &a, true);
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.status().code(), ErrorCode::kFailedPrecondition);
  EXPECT_NE(again.status().message().find("render_targets() did not render this solve's targets"), std::string::npos);
  // Another channel count than the one rendered is refused too.
  ASSERT_TRUE((*looked)->render_targets(seq->back()).ok());
  Scene colour = seq->back();
  cv::Mat c3;
  cv::merge(std::vector<cv::Mat>{colour.planes[0].color, colour.planes[0].color * 0.5, colour.planes[0].color}, c3);
  colour.planes[0].color = c3;
  auto other = (*looked)->solve(colour, nullptr, true);
  ASSERT_FALSE(other.ok());
  EXPECT_NE(other.status().message().find("another channel count"), std::string::npos);

  // Exact targets have no such renderer.
  o.targets = TargetKind::kExact;
  auto exact = Solver::create(spec, o);
  ASSERT_TRUE(exact.ok());
  EXPECT_EQ((*exact)->render_targets(seq->front()).status().code(), ErrorCode::kFailedPrecondition);
}

TEST(Adaptive, RejectsBadOptions) {
  AdaptiveOptions o;
  o.samples_per_blur_px = 0;
  EXPECT_EQ(validate(o).code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(validate(o).message().find("samples_per_blur_px"), std::string::npos);
  o = AdaptiveOptions{};
  o.probe_width = 1;
  EXPECT_FALSE(plan_adaptive(baseline::single_plane(small(), 0.7), paper_spec(), SolveOptions{}, o).ok());
  o = AdaptiveOptions{};
  o.min_pupil_samples = 0;
  EXPECT_NE(validate(o).message().find("min_pupil_samples"), std::string::npos);
  o = AdaptiveOptions{};
  o.max_dropped_weight_share = 1.0;
  EXPECT_NE(validate(o).message().find("max_dropped_weight_share"), std::string::npos);
}

}  // namespace
}  // namespace fro::solver
