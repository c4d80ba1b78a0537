#include "optics/viewer.h"

#include <cmath>
#include <string>

namespace fro::optics {

namespace {
Status check_finite_nonneg(double x, const char* name) {
  if (std::isnan(x)) return InvalidArgument(std::string(name) + " is NaN");
  if (!std::isfinite(x)) return InvalidArgument(std::string(name) + " is infinite");
  if (x < 0) return InvalidArgument(std::string(name) + " must be >= 0, got " + std::to_string(x));
  return Status::Ok();
}
}  // namespace

Status validate(const ViewerModel& v) {
  FRO_RETURN_IF_ERROR(check_finite_nonneg(v.pupil_radius_m, "pupil_radius_m"));
  FRO_RETURN_IF_ERROR(check_finite_nonneg(v.axis_distance_m, "axis_distance_m"));
  FRO_RETURN_IF_ERROR(check_finite_nonneg(v.retina_distance_m, "retina_distance_m"));
  if (v.retina_distance_m == 0) return InvalidArgument("retina_distance_m must be > 0");
  return Status::Ok();
}

Status validate(const Gaze& g) {
  const double axes[2] = {g.theta_x_deg, g.theta_y_deg};
  const char* names[2] = {"gaze theta_x_deg", "gaze theta_y_deg"};
  for (int i = 0; i < 2; ++i) {
    if (std::isnan(axes[i])) return InvalidArgument(std::string(names[i]) + " is NaN");
    if (!std::isfinite(axes[i])) return InvalidArgument(std::string(names[i]) + " is infinite");
    if (std::abs(axes[i]) >= kMaxGazeDeg)
      return OutOfRange(std::string(names[i]) + " = " + std::to_string(axes[i]) +
                        " deg: the model is defined for |theta| < 90 deg, where the gaze ray still "
                        "travels toward the layer planes");
  }
  return Status::Ok();
}

Mat3 gaze_rotation(const Gaze& g) {
  const double ax = deg_to_rad(g.theta_x_deg), ay = deg_to_rad(g.theta_y_deg);
  // Turn about +y by theta_x (z toward +x), then about the turned x axis by -theta_y (z toward +y).
  Mat3 ry;
  ry << std::cos(ax), 0, std::sin(ax), 0, 1, 0, -std::sin(ax), 0, std::cos(ax);
  Mat3 rx;
  rx << 1, 0, 0, 0, std::cos(ay), std::sin(ay), 0, -std::sin(ay), std::cos(ay);
  return ry * rx;
}

Vec3 pupil_centre(const ViewerModel& v, const Gaze& g) {
  const double r = v.axis_distance_m;
  return Vec3(0, 0, -r) + gaze_rotation(g) * Vec3(0, 0, r);
}

std::vector<PupilSample> pupil_samples(double rho, int n) {
  std::vector<PupilSample> out;
  if (n <= 1 || rho <= 0) {
    out.push_back({0, 0});
    return out;
  }
  out.reserve(static_cast<size_t>(n) * n);
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < n; ++j) {
      const double sx = (-1.0 + (2.0 * j + 1.0) / n) * rho;
      const double sy = (-1.0 + (2.0 * i + 1.0) / n) * rho;
      if (sx * sx + sy * sy <= rho * rho * (1.0 + 1e-12)) out.push_back({sx, sy});
    }
  }
  return out;
}

Ray retinal_ray(const ViewerModel&, const Mat3& R, const Vec3& pupil, double u, double v_tan, double focus_d,
                const PupilSample& s) {
  Ray ray;
  ray.origin = pupil + R * Vec3(s.sx, s.sy, 0);
  ray.direction = R * Vec3(u - focus_d * s.sx, v_tan - focus_d * s.sy, 1.0);
  return ray;
}

bool hit_plane(const Ray& ray, double depth_d, Tangent* out) {
  const Vec3& S = ray.origin;
  const Vec3& D = ray.direction;
  if (!(D.z() > 0)) return false;
  const double along = 1.0 - S.z() * depth_d;  // (Z - S.z) / Z
  if (!(along > 0)) return false;              // the plane is behind the ray's origin
  out->u = S.x() * depth_d + along * D.x() / D.z();
  out->v = S.y() * depth_d + along * D.y() / D.z();
  return true;
}

}  // namespace fro::optics
