// Sub-pixel detection of the calibration marks in camera images (CV_32FC1, any scale): crosses for
// the rotation axis, Gaussian dot grids for the per-colour alignment.
//
// Both use windowed centroids whose window edges weigh partial pixels, iterated until the window is
// centred on the estimate: for a mark whose profile is symmetric (defocus blur of a symmetric mark
// is symmetric) that is unbiased, whatever the sub-pixel phase, and it costs a few passes over a
// small window.
#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::calib {

struct CrossDetectOptions {
  double arm_length_px = 50;  // expected, camera pixels: centre to the end of an arm
  double line_width_px = 6;   // expected width of a bar in the image, blur included
  // Where to look; empty: the strongest cross-shaped feature of the image.
  std::optional<cv::Point2d> guess;
};
Status validate(const CrossDetectOptions& options);

struct CrossDetection {
  cv::Point2d centre;
  double contrast = 0;     // mean bar intensity over the background, image units
  double noise = 0;        // background rms, image units
  // rms width of the bars (the profile's second central moment, mean of both bars), camera px. It
  // grows as (blur)^2 adds to it, so its minimum over a focus sweep gives the bar's depth.
  double width_px = 0;
};
// Fails (NotFound) when nothing stands out of the noise, or the cross is cut by the image border.
Result<CrossDetection> detect_cross(const cv::Mat& image, const CrossDetectOptions& options);

struct DotDetectOptions {
  double sigma_px = 4;           // expected Gaussian sigma of a dot in the image, blur included
  double min_contrast = 0.25;    // of the brightest dot: fainter peaks are not dots
  double min_separation_px = 0;  // peaks closer than this merge (0: 4 sigma)
};
Status validate(const DotDetectOptions& options);

struct DotDetection {
  cv::Point2d centre;
  double peak = 0;
};
Result<std::vector<DotDetection>> detect_dots(const cv::Mat& image, const DotDetectOptions& options);

// Assigns detections to the grid: `predicted` holds where each grid dot should land (camera px),
// `pitch_px` the smallest distance between neighbours there. A robust translation first, then an
// affine map fitted to the matches, then matching within a quarter pitch; each grid dot gets at
// most one detection, the nearest. Unmatched grid dots (missing) and detections (spurious) are left out.
struct GridMatch {
  std::vector<std::optional<cv::Point2d>> observed;  // per grid dot
  int matched = 0;
  int unmatched_detections = 0;
};
GridMatch match_grid(const std::vector<DotDetection>& detections, const std::vector<cv::Point2d>& predicted,
                     double pitch_px);

// The fractional-window centroid used by both detectors, exposed for tests: the centre of mass of
// `profile` (background removed) within [c - half_width, c + half_width], iterated from `start`.
double windowed_centroid_1d(const std::vector<double>& profile, double start, double half_width);

}  // namespace fro::calib
