// `fro bench --repeats N` (solver/baseline/harness.h, "Repeated timings of ours"): every run is
// timed afresh, the report is the middle run's, and the runs' layers are compared bit for bit.
#include <gtest/gtest.h>

#include "solver/baseline/bench_scenes.h"
#include "solver/baseline/harness.h"

namespace fro::solver::baseline {
namespace {

ProblemSpec tiny_spec() {
  ProblemSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {70, 36, 38.0, 19.0});
  s.retina = {120, 60, 38.0, 19.0};
  s.gazes = ProblemSpec::horizontal_gazes(-10, 10, 10);
  s.focal_depths_d = {0.4, 1.0};
  s.pupil_samples = 2;
  s.weights = WeightKind::kStep;
  return s;
}

SolveOptions fast_sart(int iterations) {
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.solver = SolverKind::kSart;
  o.iterations = iterations;
  return o;
}

// The moving object's stream at the tiny size: ours only, no quality.
RealtimeCase tiny_stream(int frames, int iterations, int repeats) {
  SceneGeometry g{70, 36, {38.0, 19.0}, false, 3};
  auto sequence = moving_object_sequence(g, 1.0, 0.4, 0.10, 0.5, frames);
  EXPECT_TRUE(sequence.ok()) << sequence.status().to_string();
  RealtimeCase c;
  c.spec = tiny_spec();
  c.options = fast_sart(iterations);
  if (sequence.ok()) c.frames = *sequence;
  c.run_baseline = false;
  c.measure = false;
  c.repeats = repeats;
  return c;
}

TEST(HarnessRepeats, TheMiddleRunIsTheMedianOrTheSlowerOfTheTwoMiddleOnes) {
  EXPECT_EQ(middle_run({}), 0u);
  EXPECT_EQ(middle_run({5.0}), 0u);
  EXPECT_EQ(middle_run({1.0, 2.0}), 1u);
  EXPECT_EQ(middle_run({3.0, 1.0, 2.0}), 2u);
  EXPECT_EQ(middle_run({4.0, 1.0, 3.0, 2.0}), 2u);  // sorted 1 2 3 4: the slower middle one is 3.0
  EXPECT_EQ(middle_run({2.0, 9.0, 2.0}), 2u);       // equal times: the later run
}

TEST(HarnessRepeats, OfflineTimesEveryRunAndReportsTheMiddleOne) {
  SceneGeometry g{70, 36, {38.0, 19.0}, false, 3};
  auto scene = full_field_rgbd(g, 0.4, 1.0, 3);
  ASSERT_TRUE(scene.ok()) << scene.status().to_string();
  OfflineCase c{tiny_spec(), fast_sart(3), *scene, false, false, {}, 3};
  auto r = run_offline(c);
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  ASSERT_EQ(r->ours_runs_time_s.size(), 3u);
  for (double t : r->ours_runs_time_s) EXPECT_GT(t, 0.0);
  EXPECT_EQ(r->ours.time_s(), r->ours_runs_time_s[middle_run(r->ours_runs_time_s)]);
  EXPECT_TRUE(r->ours_runs_identical);
  ASSERT_EQ(r->ours.layers.size(), 2u);
  EXPECT_FALSE(r->ours.layers[0].empty());
}

TEST(HarnessRepeats, RealtimeRunsTheWholeStreamEveryTime) {
  auto r = run_realtime(tiny_stream(3, 2, 2));
  ASSERT_TRUE(r.ok()) << r.status().to_string();
  ASSERT_EQ(r->ours_runs_solves_per_s.size(), 2u);
  // Of two runs the slower is reported.
  EXPECT_EQ(r->solves_per_s, std::min(r->ours_runs_solves_per_s[0], r->ours_runs_solves_per_s[1]));
  EXPECT_EQ(r->frames_timed, 2);
  EXPECT_TRUE(r->ours_runs_identical);
  // The layers (the first run's, equal to every other's) are there for the quality figures.
  ASSERT_EQ(r->ours.layers.size(), 2u);
  EXPECT_FALSE(r->ours.layers[0].empty());
}

TEST(HarnessRepeats, RefusesACountOutsideItsRangeNamingIt) {
  SceneGeometry g{70, 36, {38.0, 19.0}, false, 3};
  auto scene = full_field_rgbd(g, 0.4, 1.0, 3);
  ASSERT_TRUE(scene.ok());
  for (int repeats : {0, -1, kMaxRepeats + 1}) {
    OfflineCase c{tiny_spec(), fast_sart(1), *scene, false, false, {}, repeats};
    auto r = run_offline(c);
    ASSERT_FALSE(r.ok()) << repeats;
    EXPECT_EQ(r.status().code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(r.status().message().find("repeats"), std::string::npos) << r.status().to_string();
  }
  auto rr = run_realtime(tiny_stream(2, 1, 0));
  ASSERT_FALSE(rr.ok());
  EXPECT_NE(rr.status().message().find("repeats"), std::string::npos);
}

}  // namespace
}  // namespace fro::solver::baseline
