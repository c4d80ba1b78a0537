// The daemon's own binding of the modules to the rig (RigWorkbench) on the simulated rig: jobs run
// one after another on the same camera, as in a bench session, and each must see the rig as the
// standalone command (`fro calibrate`) does.
#include <atomic>
#include <filesystem>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "daemon/rig_workbench.h"
#include "rig/config.h"

namespace fro::daemon {
namespace {

namespace fs = std::filesystem;

// The embedded system 2 rig with a fast stage clock and a small solve problem.
rig::RigConfig quick_config() {
  rig::RigConfig c = rig::default_config();
  c.sim = "seed=1";
  c.sim_stage_speedup = 100;
  c.calibration_file.clear();
  c.eye.pupil_samples = 3;
  c.eye.retina_width_px = 175;
  c.eye.retina_height_px = 88;
  c.solver.iterations = 2;
  c.solver.gazes_deg = {0};
  c.solver.focus_d = {0.4, 1.0};
  return c;
}

struct Job {
  std::atomic<bool> cancel{false};
  JobContext context{1, cancel, nullptr};
};

// The session's order: the axis calibration (which narrows the camera to a central window while it
// works) and then the colour calibration and a capture sweep. Before the fix the colour calibration
// found 54 of its 546 dots and measured no fringe, and the sweep's photographs were 320 x 320 crops.
TEST(RigWorkbench, ColourCalibrationAndSweepAfterTheAxisCalibrationSeeTheWholeSensor) {
  const rig::RigConfig config = quick_config();
  Result<std::unique_ptr<RigWorkbench>> bench = RigWorkbench::create(config);
  ASSERT_TRUE(bench.ok()) << bench.status().to_string();

  Job axis;
  CalibrateAxisRequest ar;
  ar.angles_deg = {-15, 0, 15};  // enough for the fit, and quick
  Result<nlohmann::json> a = (*bench)->calibrate_axis(ar, axis.context);
  ASSERT_TRUE(a.ok()) << a.status().to_string();

  Job colour;
  Result<nlohmann::json> c = (*bench)->calibrate_color(CalibrateColorRequest{}, colour.context);
  ASSERT_TRUE(c.ok()) << c.status().to_string();
  const int grid_dots = 13 * 7 * 3 * static_cast<int>(config.layers.size());  // calib's default grid
  EXPECT_EQ((*c)["observations"].get<int>(), grid_dots) << c->dump();
  EXPECT_EQ((*c)["dots_missing"].get<int>(), 0);
  // `fro calibrate color --rig sim` on this seed: 0.0023 px after the fit, 0.003 px of fringe.
  EXPECT_LT((*c)["residual_rms_after_px"].get<double>(), 0.01);
  EXPECT_GT((*c)["fringe_rms_measured_px"].get<double>(), 0.0);
  EXPECT_LT((*c)["fringe_rms_measured_px"].get<double>(), 0.01);

  ASSERT_TRUE((*bench)->load_scene({"builtin:fig4"}).ok());
  Job solve;
  SolveRequest sr;
  sr.method = "fro";
  ASSERT_TRUE((*bench)->solve(sr, solve.context).ok());
  const fs::path dir = fs::temp_directory_path() / ("rig-workbench-test-" + std::to_string(::getpid()));
  SweepRequest sweep;
  sweep.angles_deg = {0};
  sweep.focus_d = {0.7};
  sweep.out_dir = dir.string();
  Job sweep_job;
  Result<nlohmann::json> s = (*bench)->sweep(sweep, sweep_job.context);
  ASSERT_TRUE(s.ok()) << s.status().to_string();
  ASSERT_EQ((*s)["captures"].size(), 1u);
  const cv::Mat photo = cv::imread((dir / (*s)["captures"][0]["file"].get<std::string>()).string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(photo.size(), cv::Size(config.camera.width_px, config.camera.height_px));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fro::daemon
