// The geometry of the three-step cross-mark calibration (optics.md, "The rig" and "Pupil swim"),
// written once as templates so that Ceres differentiates exactly what the tests check against
// optics/pupil_swim.h.
//
// The stage turns the camera about +y only (theta_x). At a true turn theta the entrance pupil
// stands at P = (r sin theta, 0, r cos theta - r). The back cross is shown at tangent u2 of the back
// layer (depth d2); the front cross overlaps it in the camera when it lies on the line from P
// through the back cross. Tangents are seen from the resting pupil (the layers' own sampling).
// Depths are in diopters and may be 0 (a plane at infinity) for the back layer: every expression is
// multiplied through by the depths, so no 1/d appears.
#pragma once

#include <cmath>

namespace fro::calib::axis_model {

// The front-layer tangent on the line from the turned pupil through the back cross: the exact
// (traced) geometry.
template <typename T>
T traced_front_u(const T& r, const T& theta, double u2, double d1, double d2) {
  using std::cos;
  using std::sin;
  const T px = r * sin(theta);
  const T pz = r * cos(theta) - r;
  return d1 * px + (u2 - px * d2) * (1.0 - pz * d1) / (1.0 - pz * d2);
}

// The same from the paper's Eq. 1: the front cross sits dphi in front of the back cross's angle,
// tan dphi = r (d2 - d1) sin cos / (1 + r (d1 + d2) sin^2) (the cos^2-multiplied form). Exact only
// when the back cross lies on the gaze ray; calib/ puts it there for the nominal axis.
template <typename T>
T eq1_front_u(const T& r, const T& theta, double u2, double d1, double d2) {
  using std::atan;
  using std::cos;
  using std::sin;
  using std::tan;
  const T s = sin(theta), c = cos(theta);
  const T tan_dphi = r * (d2 - d1) * s * c / (1.0 + r * (d1 + d2) * s * s);
  return tan(atan(T(u2)) - atan(tan_dphi));
}

// The back cross in the camera's own frame, as a tangent (x / z): where the camera sees it, with its
// optical axis along the turned gaze.
template <typename T>
T back_camera_u(const T& r, const T& theta, double u2, double d2) {
  using std::cos;
  using std::sin;
  const T px = r * sin(theta);
  const T pz = r * cos(theta) - r;
  const T wx = u2 - px * d2;  // (B - P) d2, finite at d2 = 0
  const T wz = 1.0 - pz * d2;
  return (cos(theta) * wx - sin(theta) * wz) / (sin(theta) * wx + cos(theta) * wz);
}

// Where the nominal camera's gaze ray meets the back layer: the tangent to show the back cross at,
// so the camera looks at it and Eq. 1's assumption holds for the nominal axis.
inline double gaze_back_u(double r, double theta, double d2) {
  const double px = r * std::sin(theta), pz = r * std::cos(theta) - r;
  // P + s (sin, 0, cos) meets z = 1/d2: x d2 = px d2 + (1 - pz d2) tan theta.
  return px * d2 + (1.0 - pz * d2) * std::tan(theta);
}

}  // namespace fro::calib::axis_model
