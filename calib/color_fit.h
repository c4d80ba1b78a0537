// The per-colour alignment fit (docs/ALIGNMENT.md): from dot-grid centres seen by the camera, for
// every layer and colour channel, one joint Ceres problem:
//
//   camera point = H( A_j( k + m_jc (p - k) + t_jc ) )
//
// p the dot's panel position, k the panel centre; H the one camera mapping (a homography from the
// panel of layer 0 to the sensor, shared by every layer and channel); A_j an affine registration of
// layer j's reference channel to layer 0's (identity for layer 0; it takes up the layers' relative
// rotation, scale and shift); m_jc (x, y) and t_jc (x, y) the channel's magnification and shift
// relative to its layer's reference channel (identity for the reference channel). A Cauchy loss
// keeps a spurious or displaced dot from spoiling the fit. Each m and t comes with its standard
// deviation from the covariance, scaled by the inliers' residual variance.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/calibration_file.h"
#include "core/status.h"

namespace fro::calib {

struct DotObservation {
  int layer = 0;
  int channel = 1;      // 0 r, 1 g, 2 b
  int dot = 0;          // index in the grid: the same dot in every channel
  cv::Point2d panel;    // where it was shown, panel pixels
  cv::Point2d camera;   // where the camera saw it, camera pixels
};

struct ColorFitOptions {
  int reference_channel = 1;             // green
  double robust_scale_camera_px = 0.3;   // Cauchy loss scale
  double outlier_threshold_camera_px = 1.0;  // residuals over this count as rejected
  int max_iterations = 200;
};
Status validate(const ColorFitOptions& options);

struct ColorFitReport {
  std::vector<LayerAlignment> layers;  // m, t with std dev; s, o the correction
  double residual_rms_before_px = 0;   // channel vs reference, same dot, no correction (panel px)
  double residual_rms_after_px = 0;    // fit residual of the inliers (panel px)
  double camera_px_per_panel_px = 0;   // the fitted mapping's scale at the panel centre
  int observations = 0;
  int outliers = 0;
  int iterations = 0;
  bool converged = false;
};

// `panel_sizes` per layer. Every layer needs its reference channel and at least 8 dots in each
// channel it fits; a channel with too few is refused, naming it.
Result<ColorFitReport> fit_color(const std::vector<DotObservation>& observations, const std::vector<cv::Size>& panel_sizes,
                                 const ColorFitOptions& options);

}  // namespace fro::calib
