#include "optics/pupil_swim.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace fro::optics {

namespace {
Status check_depth(double d, const char* name) {
  if (std::isnan(d)) return InvalidArgument(std::string(name) + " is NaN");
  if (!std::isfinite(d)) return InvalidArgument(std::string(name) + " is infinite");
  if (d < 0) return InvalidArgument(std::string(name) + " must be >= 0 diopters, got " + std::to_string(d));
  return Status::Ok();
}
}  // namespace

Status validate(const PupilSwimInput& in) {
  FRO_RETURN_IF_ERROR(check_depth(in.d1, "d1"));
  FRO_RETURN_IF_ERROR(check_depth(in.d2, "d2"));
  if (std::isnan(in.axis_distance_m)) return InvalidArgument("axis_distance_m is NaN");
  if (!std::isfinite(in.axis_distance_m)) return InvalidArgument("axis_distance_m is infinite");
  if (in.axis_distance_m < 0) return InvalidArgument("axis_distance_m must be >= 0, got " + std::to_string(in.axis_distance_m));
  // The layers must stand in front of the turned pupil: 1/d > r for every d > 0.
  for (double d : {in.d1, in.d2}) {
    if (d * in.axis_distance_m >= 1.0)
      return OutOfRange("a layer at " + std::to_string(d) + " D stands within the rotation distance r = " +
                        std::to_string(in.axis_distance_m) + " m of the pupil");
  }
  return validate(in.gaze);
}

Result<PupilSwim> pupil_swim_closed_form(const PupilSwimInput& in) {
  FRO_RETURN_IF_ERROR(validate(in));
  const double r = in.axis_distance_m, d1 = in.d1, d2 = in.d2;
  const double ax = deg_to_rad(in.gaze.theta_x_deg), ay = deg_to_rad(in.gaze.theta_y_deg);
  const double sx = std::sin(ax), cx = std::cos(ax), sy = std::sin(ay), cy = std::cos(ay);
  // Both numerator and denominator multiplied by cos^2: the denominators are >= cos^2 + sin^2 terms > 0.
  const double tan_x = r * (d2 - d1) * sx * cx / (1.0 + r * (d1 + d2) * sx * sx);
  const double tan_y = r * (d2 - d1) * cx * sy * cy / (cx * cx * cy * cy + (1.0 + r * d1 + r * d2) * sy * sy);
  return PupilSwim{rad_to_deg(std::atan(tan_x)), rad_to_deg(std::atan(tan_y))};
}

Result<PupilSwim> pupil_swim_traced(const PupilSwimInput& in) {
  FRO_RETURN_IF_ERROR(validate(in));
  ViewerModel viewer;
  viewer.axis_distance_m = in.axis_distance_m;
  const Mat3 R = gaze_rotation(in.gaze);
  Ray gaze_ray{pupil_centre(viewer, in.gaze), R * Vec3(0, 0, 1)};
  Tangent t1, t2;
  if (!hit_plane(gaze_ray, in.d1, &t1) || !hit_plane(gaze_ray, in.d2, &t2))
    return OutOfRange("the gaze ray does not reach the layer planes");
  // Differences of angles, as atan(a) - atan(b) = atan((a - b) / (1 + a b)): no cancellation at small
  // theta, where the two angles are nearly equal.
  const double dx = std::atan2(t2.u - t1.u, 1.0 + t1.u * t2.u);
  const double dy = std::atan2(t2.v - t1.v, 1.0 + t1.v * t2.v);
  return PupilSwim{rad_to_deg(dx), rad_to_deg(dy)};
}

double max_reconstructable_cpd(double pitch_deg, double dphi_deg) {
  return 1.0 / (2.0 * (pitch_deg + std::abs(dphi_deg)));
}

Result<ResolutionReport> resolution_report(const PupilSwimInput& in, const ImageSampling& s) {
  FRO_RETURN_IF_ERROR(validate(s, "layer"));
  FRO_ASSIGN_OR_RETURN(PupilSwim closed, pupil_swim_closed_form(in));
  FRO_ASSIGN_OR_RETURN(PupilSwim traced, pupil_swim_traced(in));
  ResolutionReport rep;
  rep.closed_form = closed;
  rep.traced = traced;
  rep.nominal_cpd_x = s.nominal_cpd_x();
  rep.nominal_cpd_y = s.nominal_cpd_y();
  rep.max_cpd_x = max_reconstructable_cpd(s.pitch_x_deg(), closed.dphi_x_deg);
  rep.max_cpd_y = max_reconstructable_cpd(s.pitch_y_deg(), closed.dphi_y_deg);
  rep.resolution_loss = (rep.max_cpd_x / rep.nominal_cpd_x) * (rep.max_cpd_y / rep.nominal_cpd_y);
  return rep;
}

Result<LossMap> resolution_loss_map(const PupilSwimInput& base, const ImageSampling& s, double max_tx, double max_ty,
                                    int cols, int rows) {
  if (cols < 2 || rows < 2) return InvalidArgument("loss map needs at least 2 x 2 cells");
  if (cols * static_cast<long long>(rows) > 4'000'000) return ResourceExhausted("loss map over 4 million cells");
  for (double m : {max_tx, max_ty}) {
    if (!std::isfinite(m) || m <= 0 || m >= kMaxGazeDeg)
      return OutOfRange("loss map gaze extent must be in (0, 90) deg, got " + std::to_string(m));
  }
  LossMap map;
  for (int c = 0; c < cols; ++c) map.theta_x_deg.push_back(-max_tx + 2.0 * max_tx * c / (cols - 1));
  for (int r = 0; r < rows; ++r) map.theta_y_deg.push_back(max_ty - 2.0 * max_ty * r / (rows - 1));
  map.loss.reserve(static_cast<size_t>(cols) * rows);
  for (double ty : map.theta_y_deg) {
    for (double tx : map.theta_x_deg) {
      PupilSwimInput in = base;
      in.gaze = {tx, ty};
      FRO_ASSIGN_OR_RETURN(ResolutionReport rep, resolution_report(in, s));
      map.loss.push_back(rep.resolution_loss);
    }
  }
  return map;
}

Result<ClosedFormError> compare_closed_form_with_traced(const PupilSwimInput& base, double max_theta_deg, int steps) {
  if (steps < 2) return InvalidArgument("steps must be >= 2");
  if (!std::isfinite(max_theta_deg) || max_theta_deg <= 0 || max_theta_deg >= kMaxGazeDeg)
    return OutOfRange("max_theta_deg must be in (0, 90)");
  ClosedFormError err;
  for (int i = 0; i < steps; ++i) {
    for (int k = 0; k < steps; ++k) {
      PupilSwimInput in = base;
      in.gaze = {-max_theta_deg + 2.0 * max_theta_deg * i / (steps - 1),
                 -max_theta_deg + 2.0 * max_theta_deg * k / (steps - 1)};
      FRO_ASSIGN_OR_RETURN(PupilSwim a, pupil_swim_closed_form(in));
      FRO_ASSIGN_OR_RETURN(PupilSwim b, pupil_swim_traced(in));
      const double ex = std::abs(a.dphi_x_deg - b.dphi_x_deg), ey = std::abs(a.dphi_y_deg - b.dphi_y_deg);
      if (ex > err.max_abs_diff_x_deg) err.max_abs_diff_x_deg = ex, err.at_x = in.gaze;
      if (ey > err.max_abs_diff_y_deg) err.max_abs_diff_y_deg = ey, err.at_y = in.gaze;
    }
  }
  return err;
}

}  // namespace fro::optics
