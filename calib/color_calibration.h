// The per-colour alignment calibration: for each layer and colour channel, show a dot grid in that
// channel alone, capture it averaged, detect the dots to sub-pixel precision, then fit every layer
// and channel jointly (calib/color_fit.h). Optionally verify: show the grids again with the
// correction applied and measure the fringes that remain.
#pragma once

#include <opencv2/core.hpp>

#include "calib/color_fit.h"
#include "calib/rig_io.h"
#include "core/calibration_file.h"
#include "core/status.h"

namespace fro::calib {

struct ColorCalibrationOptions {
  cv::Size dots{13, 7};           // columns x rows
  double grid_fill = 0.85;        // of the part of the panel the camera sees at the stage angle
  double dot_sigma_px = 2.0;      // panel pixels
  int frames_averaged = 4;
  double stage_angle_deg = 0.0;
  bool auto_exposure = true;
  bool verify = true;
  ColorFitOptions fit;
};
Status validate(const ColorCalibrationOptions& options);

struct ColorCalibrationReport {
  ColorCalibration calibration;  // what goes into the calibration file
  ColorFitReport fit;
  // With verify: channel vs reference displacement with the correction applied, panel px rms.
  double fringe_rms_measured_px = -1;
  double seconds = 0;
  int frames = 0;
  int dots_missing = 0;     // grid dots not found in their capture
  int dots_spurious = 0;    // detections that matched no grid dot
};

Result<ColorCalibrationReport> calibrate_color(const RigIo& io, const ColorCalibrationOptions& options);

// Where a channel's content must be drawn so that it lands on `p` under the correction
// (docs/ALIGNMENT.md): x = k + s (p - k) + o.
cv::Point2d corrected_position(const ChannelAlignment& a, cv::Size size, cv::Point2d p);

}  // namespace fro::calib
