// Contrast-ratio curves against accommodation (optics.md "Metrics"): sweep the eye's focus, render
// the central window around the gaze axis, Fourier-transform, and divide the perceived amplitude in
// a frequency band by the amplitude of the in-focus target (focused at the scene's depth) there.
#pragma once

#include <limits>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/problem.h"
#include "solver/scene.h"

namespace fro::solver {

struct ContrastOptions {
  double focus_min_d = 0.0, focus_max_d = 2.0, focus_step_d = 0.05;
  // The band whose amplitude is compared. 1-2 cpd: the band where two layers 1.2 D apart can
  // still form a focus cue with a 4 mm pupil radius (docs/REPRODUCTION.md measures 2-4 cpd too).
  double band_min_cpd = 1.0, band_max_cpd = 2.0;
  double window_deg = 8.0;                        // central square window around the gaze axis
  int pupil_samples = 11;
  // Depth of the target plane; NaN: the scene's nearest plane.
  double target_depth_d = std::numeric_limits<double>::quiet_NaN();
};
Status validate(const ContrastOptions& o);

struct ContrastCurve {
  optics::Gaze gaze;
  double target_depth_d = 0;
  std::vector<double> focus_d;
  std::vector<double> ratio;  // perceived band amplitude / in-focus target band amplitude
  double peak_d = 0;          // focus of the largest ratio (parabolic refinement between samples)
  double peak_ratio = 0;
};

// Channel-averaged (grey) amplitudes. Uses spec's stack, eye and retinal pixel pitch.
Result<ContrastCurve> contrast_curve(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                     const optics::Gaze& gaze, const ContrastOptions& options = {});

}  // namespace fro::solver
