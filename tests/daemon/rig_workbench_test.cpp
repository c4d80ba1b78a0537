// The daemon's own binding of the modules to the rig (RigWorkbench) on the simulated rig: jobs run
// one after another on the same camera, as in a bench session, and each must see the rig as the
// standalone command (`fro calibrate`) does.
#include <algorithm>
#include <atomic>
#include <filesystem>
#include <optional>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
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


// stream.start: the layers of frame `last` of a stream of the builtin scene (still or animated),
// every frame from `first` on solved after the one before it, as the pipeline does.
std::vector<cv::Mat> streamed_layers(const std::string& start, const std::string& source, uint64_t first, uint64_t last,
                                     std::vector<bool>* block_updates = nullptr) {
  rig::RigConfig config = quick_config();
  config.stream.start = start;
  config.stream.retina_width_px = 175;
  config.stream.retina_height_px = 88;
  config.stream.gazes_deg = {0};
  config.stream.focus_d = {0.4, 1.0};
  config.stream.pupil_samples = 3;
  config.stream.iterations = 3;
  Result<std::unique_ptr<RigWorkbench>> bench = RigWorkbench::create(config);
  EXPECT_TRUE(bench.ok()) << bench.status().to_string();
  if (!bench.ok()) return {};
  EXPECT_TRUE((*bench)->load_scene({"builtin:fig4"}).ok());
  StreamStartRequest request;
  request.source = source;
  request.fps = 2;  // animated: the picture moves 10 px a frame
  Result<StreamSetup> setup = (*bench)->stream(request);
  EXPECT_TRUE(setup.ok()) << setup.status().to_string();
  if (!setup.ok()) return {};
  EXPECT_EQ(setup->description["start"], start);
  EXPECT_EQ(setup->description["targets"], "fast");
  std::optional<StreamFrame> previous;
  for (uint64_t i = first; i <= last; ++i) {
    StreamFrame f;
    f.index = i;
    EXPECT_TRUE(setup->stages.source(f).ok());
    EXPECT_TRUE(setup->stages.targets(f).ok());
    const Status solved = setup->stages.solve(f, previous ? &*previous : nullptr);
    EXPECT_TRUE(solved.ok()) << solved.to_string();
    if (block_updates) block_updates->push_back(f.block_update);
    previous = std::move(f);
  }
  return previous ? previous->layers : std::vector<cv::Mat>{};
}

bool same_layers(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
  if (a.size() != b.size() || a.empty()) return false;
  for (size_t j = 0; j < a.size(); ++j)
    if (a[j].size() != b[j].size() || a[j].type() != b[j].type() || cv::norm(a[j], b[j], cv::NORM_INF) != 0) return false;
  return true;
}

// The blend start makes each frame of a moving scene independent of the frames before it, so
// nothing of where the object was survives (the warm start's ghost); "previous" carries them on;
// auto starts a changed frame from its blend and warm-starts an unchanged one (the default,
// patched, is the next test's).
TEST(RigWorkbench, AStreamStartsAChangedFrameFromItsOwnBlendUnlessToldToWarmStart) {
  EXPECT_EQ(rig::default_config().stream.start, "patched");
  const std::vector<cv::Mat> alone = streamed_layers("blend", "animated", 3, 3);
  ASSERT_FALSE(alone.empty());
  EXPECT_TRUE(same_layers(alone, streamed_layers("blend", "animated", 0, 3)));
  EXPECT_TRUE(same_layers(alone, streamed_layers("auto", "animated", 0, 3)));
  const std::vector<cv::Mat> warm_alone = streamed_layers("previous", "animated", 3, 3);
  EXPECT_TRUE(same_layers(alone, warm_alone));  // the first frame has nothing to warm-start from
  EXPECT_FALSE(same_layers(warm_alone, streamed_layers("previous", "animated", 0, 3)));

  // A still scene: auto goes on from the previous frame's layers, as "previous" does.
  const std::vector<cv::Mat> still_warm = streamed_layers("previous", "still", 0, 3);
  EXPECT_TRUE(same_layers(still_warm, streamed_layers("auto", "still", 0, 3)));
  EXPECT_FALSE(same_layers(still_warm, streamed_layers("blend", "still", 0, 3)));
}

// patched: a changed frame starts from the last layers with its own blend where the blend changed,
// and updates only what its changed rows see; an unchanged one is solved in full as auto does.
TEST(RigWorkbench, APatchedStreamTakesBlocksForChangedFramesAndLeavesNoGhost) {
  std::vector<bool> blocks;
  const std::vector<cv::Mat> patched = streamed_layers("patched", "animated", 0, 4, &blocks);
  ASSERT_EQ(blocks.size(), 5u);
  // Frame 0 has no start, frame 1's targets are the renderer's first (rendered in full); from
  // frame 2 on a changed frame takes a block.
  EXPECT_FALSE(blocks[0]);
  EXPECT_FALSE(blocks[1]);
  EXPECT_TRUE(blocks[2] && blocks[3] && blocks[4]);
  // No ghost: nearer the frame's own blend start (no memory of where the picture was) than the
  // plain warm start is.
  const std::vector<cv::Mat> blend = streamed_layers("blend", "animated", 0, 4);
  const std::vector<cv::Mat> warm = streamed_layers("previous", "animated", 0, 4);
  ASSERT_EQ(patched.size(), blend.size());
  ASSERT_EQ(warm.size(), blend.size());
  double to_blend = 0, warm_to_blend = 0;
  for (size_t j = 0; j < blend.size(); ++j) {
    to_blend += cv::norm(patched[j], blend[j], cv::NORM_L2);
    warm_to_blend += cv::norm(warm[j], blend[j], cv::NORM_L2);
  }
  EXPECT_LT(to_blend, 0.5 * warm_to_blend) << to_blend << " against " << warm_to_blend;

  // A still scene: every frame unchanged after the first, solved in full from the last layers.
  blocks.clear();
  EXPECT_TRUE(same_layers(streamed_layers("patched", "still", 0, 3, &blocks), streamed_layers("auto", "still", 0, 3)));
  EXPECT_EQ(std::count(blocks.begin(), blocks.end(), true), 0);
}

}  // namespace
}  // namespace fro::daemon
