// Step 3 of the cross-mark calibration: the rotation-axis distance r and the stage's angle offset
// from the front-cross positions recorded over several stage angles, fitted with Ceres twice (the
// exact traced geometry and the paper's Eq. 1), each with its covariance.
//
// Unknowns: r (mm), the stage offset theta0 (true turn = stage reading + theta0, deg) and the
// front layer's horizontal misregistration delta (front-layer pixels, what step 1 cancels).
// Observations per angle: the front cross's column at overlap (front-layer pixels), and the column
// at which the camera saw the back cross (camera pixels). To first order the swim is
// r (d1 - d2) sin(theta), so theta0 and delta are confounded in the front positions alone; the
// camera's view of the back cross, placed where the camera should look, pins theta0 down.
#pragma once

#include <vector>

#include "core/calibration_file.h"
#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"

namespace fro::calib {

struct AxisGeometry {
  optics::Layer front;            // the nearer layer (larger diopters)
  optics::Layer back;
  optics::ImageSampling camera;   // the nominal camera sensor (principal point at the centre)
};
Status validate(const AxisGeometry& geometry);

struct AxisFitOptions {
  double initial_axis_distance_mm = 35.0;
  // Refuse the calibration when r is less certain than this (one standard deviation).
  double max_axis_std_mm = 1.0;
  // Layers closer than this in diopters are "at the same depth": the swim vanishes.
  double min_depth_gap_d = 0.05;
  // Measurement noise assumed before measuring (front-layer pixels), for check_observability().
  double expected_noise_px = 0.03;
  int max_iterations = 100;
};
Status validate(const AxisFitOptions& options);

// Refuses, before anything moves, a plan that cannot determine r: fewer than two distinct angles,
// layers at the same depth, or angles so small that the predicted standard deviation of r under
// `expected_noise_px` exceeds `max_axis_std_mm` (the message says which angles would do).
Status check_observability(const std::vector<double>& stage_angles_deg, const AxisGeometry& geometry,
                           const AxisFitOptions& options);

struct AxisFitReport {
  AxisFit traced;  // the estimate to use
  AxisFit eq1;     // the paper's closed form, for comparison
  std::vector<double> residuals_traced_px;  // front-layer pixels, one per measurement
  std::vector<double> residuals_eq1_px;
  // The noise the fit found (rms of all residuals, front-layer pixels), used to scale the covariance.
  double noise_px = 0;
};

Result<AxisFitReport> fit_axis(const std::vector<AxisMeasurement>& measurements, const AxisGeometry& geometry,
                               const AxisFitOptions& options);

// The models, for the measurement loop's first guess and for tests.
struct AxisParams {
  double axis_distance_mm = 35.0;
  double stage_offset_deg = 0.0;
  double layer_offset_px = 0.0;
};
enum class AxisModel { kTraced, kEq1 };
// Front-layer column at which the front cross overlaps a back cross shown at `back_col`.
double predict_front_col(const AxisGeometry& g, const AxisParams& p, AxisModel model, double stage_deg,
                         double back_col);
// Camera column at which the camera sees the back cross.
double predict_back_camera_col(const AxisGeometry& g, const AxisParams& p, double stage_deg, double back_col);
// The back-layer column where the camera looks at stage reading `stage_deg` for axis r.
double gaze_back_col(const AxisGeometry& g, double axis_distance_mm, double stage_deg);

}  // namespace fro::calib
