// Test patterns for calibration, rendered in linear light (CV_32FC3, BGR, values in [0, 1]) in the
// coordinates of the layer image as the viewer sees it: x to the right, y down, pixel centres at
// integer coordinates, so pixel (0, 0) covers [-0.5, 0.5]^2. Send them through the OutputPipeline
// (identity alignment while measuring the optics) like any layer image.
//
// Every pattern is drawn by exact area coverage or an analytic profile, so the intensity-weighted
// centre of a cross bar or a dot is its requested sub-pixel position.
#pragma once

#include <optional>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "display/alignment.h"

namespace fro::display {

// Which channels a pattern lights: one colour, or all three (white) when `channel` is empty.
struct PatternColour {
  std::optional<Channel> channel;  // empty: white
  float level = 1.0f;              // linear level of the lit channels, in [0, 1]
};

// A cross of two bars: a horizontal bar y in [cy - w/2, cy + w/2], x in [cx - L, cx + L], and a
// vertical one likewise; each pixel gets the area of its square covered by the union of the bars.
struct CrossPattern {
  cv::Size size{700, 350};
  cv::Point2d centre{349.5, 174.5};  // sub-pixel; the default is the image centre
  double arm_length_px = 24.0;       // L: from the centre to the end of each arm
  double line_width_px = 2.0;        // w
  PatternColour colour;
};
Status validate(const CrossPattern& pattern);
Result<cv::Mat> render_cross(const CrossPattern& pattern);

// A grid of Gaussian dots, I = level exp(-r^2 / (2 sigma^2)), cut off at 4 sigma.
struct DotGridPattern {
  cv::Size size{700, 350};
  cv::Size count{9, 5};              // columns x rows
  cv::Point2d pitch_px{70.0, 60.0};  // distance between neighbouring dots
  // Centre of the grid; the default is the image centre. Dot (i, j) sits at
  // centre + ((i - (cols - 1) / 2) pitch.x, (j - (rows - 1) / 2) pitch.y).
  std::optional<cv::Point2d> centre;
  double sigma_px = 2.0;
  PatternColour colour;
};
Status validate(const DotGridPattern& pattern);
// The dot centres, row-major (row 0 at the top, left to right), in the order calib should match.
std::vector<cv::Point2d> dot_centres(const DotGridPattern& pattern);
Result<cv::Mat> render_dot_grid(const DotGridPattern& pattern);

// A grating I = mean + amplitude wave(2 pi ((x - kx) cos(a) + (y - ky) sin(a)) / period + phase),
// k the image centre, wave = cos (sinusoidal) or sign(cos) (square; point-sampled at pixel centres).
struct GratingPattern {
  cv::Size size{700, 350};
  double period_px = 16.0;
  double angle_deg = 0.0;  // 0: bars vertical (the intensity varies along x)
  double phase_rad = 0.0;
  float mean = 0.5f;
  float amplitude = 0.5f;  // mean +- amplitude must stay within [0, 1]
  bool square = false;
  std::optional<Channel> channel;  // empty: all three channels
};
Status validate(const GratingPattern& pattern);
Result<cv::Mat> render_grating(const GratingPattern& pattern);

// A black image of `size`, for the layers a pattern is not shown on.
cv::Mat black_image(cv::Size size);

}  // namespace fro::display
