// The whole colour calibration against the simulated rig, checked against its hidden truth.
#include <gtest/gtest.h>

#include "calib/color_calibration.h"
#include "tools/fro/calibrate_sim_rig.h"

namespace fro::calib {
namespace {

TEST(ColorCalibrationSim, RecoversScalesAndOffsets) {
  sim::SimOptions so;
  so.seed = 2;
  auto b = bind_sim_rig(so, "sim:seed=2");
  ASSERT_TRUE(b.ok()) << b.status().to_string();
  ColorCalibrationOptions o;
  o.frames_averaged = 2;
  o.dots = {9, 5};
  auto rep = calibrate_color((*b)->io, o);
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  const auto& truth = (*b)->rig->truth();
  for (size_t j = 0; j < 2; ++j)
    for (size_t c : {0u, 2u}) {
      const auto& t = truth.layers[j].channel[c];
      const ChannelAlignment& a = rep->calibration.layers[j].channels[c];
      EXPECT_NEAR(a.scale[0], 1.0 / t.magnification_x, 5e-4) << j << c;
      EXPECT_NEAR(a.scale[1], 1.0 / t.magnification_y, 5e-4) << j << c;
      EXPECT_NEAR(a.offset_px[0], -t.offset_x_px / t.magnification_x, 0.2) << j << c;
      EXPECT_NEAR(a.offset_px[1], -t.offset_y_px / t.magnification_y, 0.2) << j << c;
    }
  EXPECT_GT(rep->calibration.residual_rms_before_px, rep->calibration.residual_rms_after_px);
  EXPECT_GE(rep->fringe_rms_measured_px, 0.0);
  EXPECT_LT(rep->fringe_rms_measured_px, 0.3);
}

}  // namespace
}  // namespace fro::calib
