// Planar images sampled uniformly in tangent space (optics.md, "Image sampling"). Used for layers,
// retinal images and camera sensors alike; stored upright as the viewer sees them, row 0 at the top.
#pragma once

#include <cmath>

#include "core/status.h"

namespace fro::optics {

inline constexpr double kPi = 3.14159265358979323846;
inline double deg_to_rad(double deg) { return deg * kPi / 180.0; }
inline double rad_to_deg(double rad) { return rad * 180.0 / kPi; }

struct ImageSampling {
  int width = 0;
  int height = 0;
  double fov_x_deg = 0;
  double fov_y_deg = 0;

  // Width of the image plane at unit distance: 2 tan(fov/2).
  double tangent_span_x() const { return 2.0 * std::tan(deg_to_rad(fov_x_deg) / 2.0); }
  double tangent_span_y() const { return 2.0 * std::tan(deg_to_rad(fov_y_deg) / 2.0); }

  // Tangent of pixel centre (col j, row i): u = (j + 0.5 - W/2) * span_x / W, v = (H/2 - i - 0.5) * span_y / H.
  double u_of_col(double col) const { return (col + 0.5 - width / 2.0) * tangent_span_x() / width; }
  double v_of_row(double row) const { return (height / 2.0 - row - 0.5) * tangent_span_y() / height; }
  // The inverse: continuous pixel coordinates of a tangent (pixel centres at integers).
  double col_of_u(double u) const { return u * width / tangent_span_x() + width / 2.0 - 0.5; }
  double row_of_v(double v) const { return height / 2.0 - 0.5 - v * height / tangent_span_y(); }

  // Mean pixel pitch in degrees (the paper's p: 38 deg / 700 px).
  double pitch_x_deg() const { return fov_x_deg / width; }
  double pitch_y_deg() const { return fov_y_deg / height; }
  // Nyquist frequency of the mean pitch, cycles per degree: 1 / (2 p).
  double nominal_cpd_x() const { return 1.0 / (2.0 * pitch_x_deg()); }
  double nominal_cpd_y() const { return 1.0 / (2.0 * pitch_y_deg()); }

  long long pixel_count() const { return static_cast<long long>(width) * height; }
};

// Refuses sizes that are not positive, fields of view outside (0, 180) deg, and non-finite values.
// `name` goes into the message ("layer 0", "retina").
Status validate(const ImageSampling& s, const char* name);

}  // namespace fro::optics
