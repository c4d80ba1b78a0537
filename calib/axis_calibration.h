// The rotation-axis calibration, the paper's three steps (optics.md, "The rig"):
//   1. at the first angle a cross on each layer where the camera looks; the front cross is moved
//      until the two overlap;
//   2. at each further stage angle the crosses follow the gaze, pupil swim separates them, and the
//      front cross is moved again until they overlap; its position is recorded;
//   3. r and the stage offset follow from the layer gap and the positions (calib/axis_fit.h).
// Step 1 is simply the first angle of step 2: the fit's layer offset is what it cancels.
//
// The overlap is found by a FrontCrossAligner: automatically, in a closed loop on the camera (one
// layer shown at a time, so the crosses are told apart whatever the camera's colour), or by a
// person with the arrow keys (calib/interactive.h).
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "calib/axis_fit.h"
#include "calib/detect.h"
#include "calib/rig_io.h"
#include "core/calibration_file.h"
#include "core/status.h"

namespace fro::calib {

struct AxisCalibrationOptions {
  std::vector<double> stage_angles_deg = {-15, -10, -5, 0, 5, 10, 15};
  int front_layer = -1;  // -1: the nearer layer (the larger diopters)
  int back_layer = -1;   // -1: the farther one
  int frames_averaged = 4;
  double cross_arm_px = 24.0;   // panel pixels, centre to the end of an arm
  double cross_line_px = 2.0;   // panel pixels
  // The closed loop stops once the two crosses lie this close in the camera.
  double overlap_tolerance_camera_px = 0.02;
  int max_loop_steps = 8;
  // The camera window around its centre that the crosses are looked for in (0: the full sensor).
  int camera_window_px = 320;
  bool auto_exposure = true;
  // Measure each layer's depth by a focus sweep of a motorised lens before the angles (depth from
  // focus: the bars' squared width is a parabola in the focus, its vertex the depth). The swim goes
  // with r (d1 - d2), so an error in the gap is the same relative error in r. Skipped, with the
  // nominal depths used, where the lens cannot focus.
  bool measure_depths = true;
  double focus_sweep_d = 0.45;  // half-range of the sweep around the nominal depth
  int focus_steps = 7;
  AxisFitOptions fit;
};
Status validate(const AxisCalibrationOptions& options);

// Everything the aligner needs at one angle.
struct AlignRequest {
  double stage_angle_deg = 0;
  int index = 0, count = 0;        // this angle's place among all
  cv::Point2d back_px;             // where the back cross is shown (back-layer pixels)
  cv::Point2d front_start_px;      // the model's guess for the overlap (front-layer pixels)
  cv::Point2d back_seen_camera_px; // the back cross as the camera saw it alone
};
struct AlignResult {
  cv::Point2d front_px;
  double overlap_error_camera_px = 0;  // the last measured separation (0 when not measured)
  int steps = 0;
};

class AxisCalibrationRun;

class FrontCrossAligner {
 public:
  virtual ~FrontCrossAligner() = default;
  virtual std::string method() const = 0;  // "cross_marks_auto", "cross_marks_interactive"
  virtual Result<AlignResult> align(AxisCalibrationRun& run, const AlignRequest& request) = 0;
};

// The state of a run, for aligners: it shows crosses and measures them through the camera.
class AxisCalibrationRun {
 public:
  AxisCalibrationRun(RigSession& session, const AxisCalibrationOptions& options, int front, int back);

  // Shows the front cross at `front_px` and/or the back cross at `back_px` (nullopt: that layer black).
  Status show_crosses(std::optional<cv::Point2d> front_px, std::optional<cv::Point2d> back_px);
  // Shows one cross alone, averages frames, and finds it in the camera (camera pixels).
  Result<cv::Point2d> measure_front(cv::Point2d front_px, std::optional<cv::Point2d> guess);
  Result<cv::Point2d> measure_back(cv::Point2d back_px, std::optional<cv::Point2d> guess);
  // The layer's depth by a focus sweep of a cross at its centre (see measure_depths).
  struct Depth {
    double depth_d = 0, std_d = 0;
  };
  Result<Depth> measure_depth(int layer);
  // The depths the crosses are focused at (nominal until measured).
  void set_focus_depths(double front_d, double back_d) { focus_front_d_ = front_d, focus_back_d_ = back_d; }
  // Camera pixels per front-layer pixel (x, y), from the nominal samplings.
  cv::Point2d camera_per_front_px() const { return gain_; }
  const AxisCalibrationOptions& options() const { return options_; }
  RigSession& session() { return session_; }

 private:
  Result<CrossDetection> measure(int layer, cv::Point2d px, std::optional<cv::Point2d> guess, double focus_d);
  RigSession& session_;
  const AxisCalibrationOptions& options_;
  int front_, back_;
  cv::Point2d gain_;
  cv::Point2d window_origin_;  // of the camera window in sensor pixels
  double focus_front_d_ = 0, focus_back_d_ = 0;
};

// The closed loop: measure both crosses, move the front one by the separation over the gain, repeat.
class AutomaticAligner final : public FrontCrossAligner {
 public:
  std::string method() const override { return "cross_marks_auto"; }
  Result<AlignResult> align(AxisCalibrationRun& run, const AlignRequest& request) override;
};

struct AxisCalibrationReport {
  AxisCalibration calibration;  // what goes into the calibration file
  AxisFitReport fit;
  double seconds = 0;           // wall time of the whole calibration
  int frames = 0;               // camera frames grabbed
  int loop_steps = 0;           // over all angles
  double exposure_us = 0;
  std::string depths_from = "nominal";  // "focus" when measured
  double front_depth_std_d = 0, back_depth_std_d = 0;
};

// Runs the calibration on the rig. Refuses a plan that cannot determine r before anything moves
// (check_observability), and a measurement the fit cannot trust after.
Result<AxisCalibrationReport> calibrate_axis(const RigIo& io, const AxisCalibrationOptions& options,
                                             FrontCrossAligner& aligner);

}  // namespace fro::calib
