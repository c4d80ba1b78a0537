// Pupil swim (the paper's Eq. 1) and the resolution it leaves to retinal optimization (optics.md).
#pragma once

#include <vector>

#include "core/status.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::optics {

struct PupilSwimInput {
  double d1 = 1.0;                 // front layer depth, diopters (>= 0; 0 is infinity)
  double d2 = 0.4;                 // back layer depth, diopters
  double axis_distance_m = 0.0125; // r (>= 0; 0 means no swim)
  Gaze gaze;
};

Status validate(const PupilSwimInput& in);

struct PupilSwim {
  // Angular separation of the two layers along the gaze ray, seen from the resting pupil; signed
  // (positive when d2 > d1 and the gaze is positive).
  double dphi_x_deg = 0;
  double dphi_y_deg = 0;
};

// The paper's closed form, evaluated in its cos^2-multiplied form so theta -> 0 gives 0, not 0/0,
// and theta -> 90 deg gives 0, not inf/inf:
//   tan dphi_x = r (d2 - d1) sin cos / (1 + r (d1 + d2) sin^2)                  (sin, cos of theta_x)
//   tan dphi_y = r (d2 - d1) cos_x sin_y cos_y / (cos_x^2 cos_y^2 + (1 + r d1 + r d2) sin_y^2)
Result<PupilSwim> pupil_swim_closed_form(const PupilSwimInput& in);

// The traced geometry: the gaze ray of the turned viewer meets both planes; dphi per axis is the
// difference of atan(x/z) and atan(y/z) of the two hits seen from the resting pupil.
Result<PupilSwim> pupil_swim_traced(const PupilSwimInput& in);

// Highest frequency retinal optimization can reconstruct: 1 / (2 (p + |dphi|)) cpd, p in degrees.
double max_reconstructable_cpd(double pitch_deg, double dphi_deg);

struct ResolutionReport {
  PupilSwim closed_form;
  PupilSwim traced;
  double nominal_cpd_x = 0, nominal_cpd_y = 0;
  double max_cpd_x = 0, max_cpd_y = 0;  // from the closed form, as the paper computes them
  double resolution_loss = 0;           // (max_cpd_x / nominal_x) * (max_cpd_y / nominal_y): 1 = no loss
};

Result<ResolutionReport> resolution_report(const PupilSwimInput& in, const ImageSampling& layer_sampling);

// The resolution-loss map (the paper's Fig. 3): loss over a grid of gazes, row-major, row 0 at the
// largest theta_y.
struct LossMap {
  std::vector<double> theta_x_deg;  // columns
  std::vector<double> theta_y_deg;  // rows, descending
  std::vector<double> loss;         // rows * cols
};
Result<LossMap> resolution_loss_map(const PupilSwimInput& base, const ImageSampling& layer_sampling,
                                    double max_theta_x_deg, double max_theta_y_deg, int cols, int rows);

// Largest |closed form - traced| over a gaze grid, for docs/OPTICS.md.
struct ClosedFormError {
  double max_abs_diff_x_deg = 0, max_abs_diff_y_deg = 0;
  Gaze at_x, at_y;
};
Result<ClosedFormError> compare_closed_form_with_traced(const PupilSwimInput& base, double max_theta_deg, int steps);

}  // namespace fro::optics
