// The real Workbench: the rig assembled from its config (rig/rig.h), the solver, the calibrations
// and the display's output pipeline, driven for the controller.
//
// Results the bench session's report needs are written as files when a request names an output
// folder (solve out_dir, sweep out_dir); the calibration file is written atomically, only when a
// calibration succeeds, so a cancelled or interrupted one leaves the previous file as it was.
#pragma once

#include <condition_variable>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "core/calibration_file.h"
#include "daemon/workbench.h"
#include "display/output_pipeline.h"
#include "rig/config.h"
#include "rig/rig.h"
#include "solver/scene.h"
#include "solver/solve.h"

namespace fro::daemon {

class RigWorkbench final : public Workbench {
 public:
  static Result<std::unique_ptr<RigWorkbench>> create(const rig::RigConfig& config);
  ~RigWorkbench() override;

  nlohmann::json describe() const override;
  Status check_devices() override;
  Status reconnect() override;
  Result<nlohmann::json> load_scene(const LoadSceneRequest& request) override;
  Result<nlohmann::json> solve(const SolveRequest& request, JobContext& job) override;
  Result<nlohmann::json> show(const ShowRequest& request) override;
  Result<nlohmann::json> calibrate_axis(const CalibrateAxisRequest& request, JobContext& job) override;
  Status axis_key(const AxisKeyRequest& request) override;
  Result<nlohmann::json> calibrate_color(const CalibrateColorRequest& request, JobContext& job) override;
  Result<nlohmann::json> sweep(const SweepRequest& request, JobContext& job) override;
  Result<nlohmann::json> stage_status() override;
  Result<nlohmann::json> stage_motion(const StageRequest& request, JobContext& job) override;
  Result<StreamSetup> stream(const StreamStartRequest& request) override;
  void stream_ended(const StreamStats& stats) override;
  Result<nlohmann::json> sim_fault(const SimFaultRequest& request) override;
  Result<nlohmann::json> sim_truth() override;

 private:
  struct Solved {
    std::vector<cv::Mat> layers;
    nlohmann::json summary;
  };
  explicit RigWorkbench(std::unique_ptr<rig::Rig> rig);
  solver::ProblemSpec problem_spec(const std::string& weights) const;
  Result<solver::SolveOptions> solve_options(const SolveRequest& request, const rig::SolverConfig& preset) const;
  // Shows linear layers through the output pipeline (with the colour alignment) on the panels.
  Status present_layers(const std::vector<cv::Mat>& layers);
  // Merges `update` into the calibration file (axis or colour), atomically.
  Status save_calibration(const std::function<void(CalibrationFile&)>& update);
  Status apply_alignment(const ColorCalibration& color);
  // The RigIo for a calibration job: stage moves report progress, and stage moves and camera grabs
  // stop at a cancel. `camera_holder` keeps the job's camera wrapper alive for the job.
  calib::RigIo job_rig_io(JobContext& job, const std::string& what, int total_moves, std::unique_ptr<capture::Camera>& camera_holder);

  std::unique_ptr<rig::Rig> rig_;
  // The backends have one user at a time: a job, a stream, or a quick request.
  mutable std::mutex rig_mutex_;
  std::unique_ptr<display::OutputPipeline> output_;
  uint64_t frame_index_ = 0;

  // What has been loaded, solved, calibrated (quick to read for status).
  mutable std::mutex info_mutex_;
  std::shared_ptr<const solver::Scene> scene_;
  std::string scene_name_;
  std::map<std::string, Solved> solved_;
  std::string last_method_;
  nlohmann::json calibration_summary_ = nlohmann::json::object();
  nlohmann::json last_stream_;
  nlohmann::json stage_cache_;
  std::string device_error_;

  // Keys for an interactive axis calibration (axis_key requests), consumed by its aligner.
  std::mutex keys_mutex_;
  std::condition_variable keys_cv_;
  std::deque<AxisKeyRequest> keys_;
  bool interactive_running_ = false;
};

// A procedural test picture (bars of several spatial frequencies, discs, colour patches), linear
// BGR in [0, 1], deterministic; the "builtin:fig4" scene floats it between the layers.
cv::Mat builtin_picture(cv::Size size);

}  // namespace fro::daemon
