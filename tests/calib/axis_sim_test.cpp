// The whole automatic axis calibration against the simulated rig (through the interfaces only),
// checked against the sim's hidden truth.
#include <gtest/gtest.h>

#include "calib/axis_calibration.h"
#include "tools/fro/calibrate_sim_rig.h"

namespace fro::calib {
namespace {

sim::SimOptions small_rig(uint64_t seed, bool eye) {
  sim::SimOptions o;
  o.seed = seed;
  o.eye = eye;
  return o;
}

AxisCalibrationOptions quick_options() {
  AxisCalibrationOptions o;
  o.stage_angles_deg = {-15, -7.5, 0, 7.5, 15};
  o.frames_averaged = 2;
  o.camera_window_px = 256;
  return o;
}

TEST(AxisCalibrationSim, RecoversTheAxisOfTheCamera) {
  auto b = bind_sim_rig(small_rig(3, false), "sim:seed=3");
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  AutomaticAligner aligner;
  auto rep = calibrate_axis((*b)->io, quick_options(), aligner);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  const auto& truth = (*b)->rig->truth();
  const double r_true = truth.camera.axis_distance_m * 1000.0;
  const AxisFit& f = rep->calibration.traced;
  EXPECT_NEAR(f.axis_distance_mm.value, r_true, 1.5) << "std " << f.axis_distance_mm.std_dev;
  EXPECT_NEAR(f.stage_offset_deg.value, truth.camera.stage_angle_offset_deg, 0.05);
  EXPECT_GT(f.axis_distance_mm.std_dev, 0.0);
  EXPECT_EQ(rep->calibration.measurements.size(), 5u);
  for (const auto& m : rep->calibration.measurements) EXPECT_LT(m.overlap_error_camera_px, 0.2);
  EXPECT_EQ(rep->calibration.method, "cross_marks_auto");
}

TEST(AxisCalibrationSim, RefusesAnglesTooSmallBeforeMoving) {
  auto b = bind_sim_rig(small_rig(1, false), "sim");
  ASSERT_TRUE(b.ok());
  int moves = 0;
  auto inner = (*b)->io.move_stage_to;
  (*b)->io.move_stage_to = [&](double d) {
    ++moves;
    return inner(d);
  };
  AxisCalibrationOptions o = quick_options();
  o.stage_angles_deg = {-0.3, 0, 0.3};
  AutomaticAligner aligner;
  auto rep = calibrate_axis((*b)->io, o, aligner);
  ASSERT_FALSE(rep.ok());
  EXPECT_NE(rep.status().message().find("too small for the noise"), std::string::npos) << rep.status().message();
  EXPECT_EQ(moves, 0);
}

}  // namespace
}  // namespace fro::calib
