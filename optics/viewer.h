// The thin-lens viewer: an eye, or the rig camera that stands in for it (optics.md).
// World frame: origin at the resting pupil centre, +z toward the display, +x right, +y up.
// The viewer turns about C = (0, 0, -r); its pupil centre is P = C + R (0, 0, r).
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/status.h"
#include "optics/sampling.h"

namespace fro::optics {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

struct ViewerModel {
  double pupil_radius_m = 0.004;      // the paper's eye: 4 mm radius
  double retina_distance_m = 0.025;   // pupil to retina (only scales the retina; sampling is angular)
  double axis_distance_m = 0.0125;    // r: rotation centre behind the pupil

  static ViewerModel paper_eye() { return {}; }
  // The rig camera: 12 mm lens at f/2.8 (entrance-pupil radius f / 2N = 2.14 mm), axis 35 mm behind.
  static ViewerModel rig_camera() { return {0.012 / (2.0 * 2.8), 0.012, 0.035}; }
};

Status validate(const ViewerModel& v);

// Gaze (theta_x, theta_y) in degrees: a turn about +y by theta_x (positive looks right), then about
// the turned x axis by theta_y (positive looks up).
struct Gaze {
  double theta_x_deg = 0;
  double theta_y_deg = 0;
};

// The model is defined while the gaze ray still moves toward the layers: |theta| < 90 deg on each
// axis. At 90 deg the gaze is parallel to the layer planes; beyond, it looks away from them.
inline constexpr double kMaxGazeDeg = 90.0;
Status validate(const Gaze& g);

// R: columns are the eye's x, y and z (gaze) axes in world coordinates.
Mat3 gaze_rotation(const Gaze& g);
// P = C + R (0, 0, r).
Vec3 pupil_centre(const ViewerModel& v, const Gaze& g);

// Pupil samples (sx, sy) in metres, in the pupil's own frame: an N x N grid of cell centres over
// [-rho, rho]^2, clipped to the disk. N = 1 gives the pinhole (the centre). Never empty for N >= 1.
struct PupilSample {
  double sx, sy;
};
std::vector<PupilSample> pupil_samples(double pupil_radius_m, int samples_per_side);

// A ray, origin on the pupil, direction not normalised.
struct Ray {
  Vec3 origin;
  Vec3 direction;
};

// The ray from pupil sample s toward the conjugate point of retinal tangent (u, v) for the viewer
// focused at `focus_d` diopters: F = P + (1/f) R (u, v, 1). The direction R (u - f sx, v - f sy, 1)
// equals (F - S) f, which stays finite at f = 0 (parallel rays).
Ray retinal_ray(const ViewerModel& v, const Mat3& R, const Vec3& pupil, double u, double v_tan, double focus_d,
                const PupilSample& s);

// Where a ray meets the plane z = 1/d, as tangents (x/z, y/z) seen from the world origin. Written as
// u = S.x d + (1 - S.z d) D.x / D.z so that d = 0 (a plane at infinity) is the limit, not 0 * inf.
// Returns false when the ray does not travel toward the plane (D.z <= 0).
struct Tangent {
  double u, v;
};
bool hit_plane(const Ray& ray, double depth_d, Tangent* out);

}  // namespace fro::optics
