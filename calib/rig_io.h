// What the calibrations need from a rig, as interfaces only: the panels, the camera, the stage and
// the nominal geometry. Tests bind it to the simulated rig, the app layer to the hardware (the
// stage through firmware-host's RigDevice); calib/ never knows which.
#pragma once

#include <chrono>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "capture/camera.h"
#include "core/status.h"
#include "display/output_pipeline.h"
#include "display/panel.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::calib {

struct RigIo {
  std::string rig_id;                          // goes into the calibration file
  std::vector<display::Panel*> panels;         // one per layer, in rig order
  capture::Camera* camera = nullptr;           // started or not: calib configures and starts it
  // Turns the stage to an absolute reading in degrees and returns once it has settled.
  std::function<Status(double deg)> move_stage_to;
  optics::LayerStack layers;                   // nominal depths and samplings, rig order
  optics::ImageSampling camera_sampling;       // the nominal sensor: resolution and field of view
  double nominal_axis_distance_mm = 35.0;      // where the crosses are put before the axis is known
  // Mirror flips and transfer function of the panels: calib renders linear patterns and sends them
  // through the display's own output pipeline (identity alignment while measuring).
  display::OutputPipelineOptions output;
  // The camera settings calib starts from (pixel format, exposure); it may change exposure, focus
  // and region on top of them.
  capture::CameraSettings camera_settings;
  std::chrono::milliseconds grab_timeout{2000};
  int settle_frames = 0;  // frames to drop after the panels change (0 for the sim; 1-2 at the bench)
};
Status validate(const RigIo& io);

// The panels, camera and pattern pipeline of one calibration run, on top of a RigIo.
class RigSession {
 public:
  static Result<RigSession> open(const RigIo& io);
  ~RigSession();
  RigSession(RigSession&&) noexcept;
  RigSession& operator=(RigSession&&) = delete;
  RigSession(const RigSession&) = delete;

  const RigIo& io() const { return *io_; }
  size_t layer_count() const { return io_->panels.size(); }

  // Shows linear patterns (CV_32FC3 BGR, the panel's size), one per layer, all committed together.
  // An empty Mat shows black.
  Status show(const std::vector<cv::Mat>& linear_layers);
  // Restarts the camera with a region of interest (empty: the full sensor).
  Status set_region(std::optional<cv::Rect> region);
  // Focuses a motorised lens at `focus_d` diopters; a lens that cannot is left as it is (the blur
  // stays symmetric, so the detected centres do not move) and focus_supported() turns false.
  Status set_focus(double focus_d);
  bool focus_supported() const { return focus_supported_; }
  std::optional<cv::Rect> region() const { return region_; }
  Status set_exposure_us(double exposure_us);
  double exposure_us() const;

  // The mean of `frames` frames as one CV_32FC1 image in [0, 1] of full scale (colour frames summed
  // over their channels then divided by 3), after the settle frames.
  Result<cv::Mat> capture_mean(int frames);
  int frames_grabbed() const { return frames_grabbed_; }

 private:
  explicit RigSession(const RigIo& io);
  Result<cv::Mat> grab_one();

  const RigIo* io_;
  std::optional<display::OutputPipeline> pipeline_;
  capture::CameraSettings settings_;
  std::optional<cv::Rect> region_;
  bool focus_supported_ = true;
  bool started_ = false;
  int frames_grabbed_ = 0;
  uint64_t frame_index_ = 0;
};

// Finds the exposure at which the brightest pixel of the shown pattern reaches `target` of full
// scale (0.5 .. 0.9), in a few steps, starting from the current exposure.
Status auto_expose(RigSession& session, double target = 0.7, int frames = 1);

}  // namespace fro::calib
