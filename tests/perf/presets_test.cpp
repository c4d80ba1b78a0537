// Presets set the knobs they name and leave the rest alone.
#include <gtest/gtest.h>

#include "solver/presets.h"

namespace fro::solver {
namespace {

TEST(Presets, ParseAndName) {
  for (Preset p : {Preset::kRealtime, Preset::kBalanced, Preset::kReference}) {
    auto back = parse_preset(to_string(p));
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(*back, p);
  }
  auto bad = parse_preset("fastest");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("fastest"), std::string::npos);
}

TEST(Presets, ReferenceIsThePapersOfflineProblem) {
  ProblemSpec spec;
  spec.focal_depths_d = {0.7};
  spec.retina = {300, 150, 38.0, 19.0};
  SolveOptions o;
  o.method = Method::kRo;
  o.threads = 2;
  apply_preset(Preset::kReference, &spec, &o);
  EXPECT_EQ(o.model, ModelKind::kExact);
  EXPECT_EQ(o.solver, SolverKind::kSart);
  EXPECT_EQ(o.iterations, 100);
  EXPECT_EQ(spec.pupil_samples, 11);
  EXPECT_EQ(spec.retina.width, 1200);
  EXPECT_EQ(spec.retina.height, 600);
  EXPECT_DOUBLE_EQ(spec.retina.fov_x_deg, 38.0);  // the field of view is left as it was
  EXPECT_TRUE(spec.focal_depths_d.empty());
  EXPECT_EQ(spec.auto_focal_count, 5);
  ASSERT_EQ(spec.gazes.size(), 7u);
  EXPECT_DOUBLE_EQ(spec.gazes.front().theta_x_deg, -15.0);
  EXPECT_DOUBLE_EQ(spec.gazes.back().theta_x_deg, 15.0);
  EXPECT_EQ(o.method, Method::kRo);  // not a preset knob
  EXPECT_EQ(o.threads, 2);
  EXPECT_TRUE(validate(spec).ok());
  EXPECT_TRUE(validate(o).ok());
}

TEST(Presets, RealtimeIsCheaperThanReferenceOnEveryKnob) {
  const PresetKnobs rt = preset_knobs(Preset::kRealtime), ref = preset_knobs(Preset::kReference);
  EXPECT_EQ(rt.model, ModelKind::kFast);
  EXPECT_LT(rt.iterations, ref.iterations);
  EXPECT_LT(rt.pupil_samples, ref.pupil_samples);
  EXPECT_LT(static_cast<long>(rt.retina_width) * rt.retina_height, static_cast<long>(ref.retina_width) * ref.retina_height);
  EXPECT_LE(rt.focal_count * rt.gaze_count, ref.focal_count * ref.gaze_count);
  const nlohmann::json j = describe(Preset::kRealtime);
  EXPECT_EQ(j["preset"], "realtime");
  EXPECT_EQ(j["model"], "fast");
}

}  // namespace
}  // namespace fro::solver
