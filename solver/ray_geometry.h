// Internal: the rays of optics.md in a form the inner loops can afford. For one view and one pupil
// sample, the ray of retinal pixel (col, row) starts at S = P + R (sx, sy, 0) and travels along
// D = R (u - f sx, v - f sy, 1), which is linear in (col, row, 1): D = M (col, row, 1). Its hit on
// the plane z = 1/d in tangents is S.xy d + (1 - S.z d) D.xy / D.z (optics::hit_plane), then pixel
// coordinates by the plane's sampling (ImageSampling::col_of_u). tests/solver/ray_geometry_test.cpp
// checks every coefficient against optics::retinal_ray + optics::hit_layer_pixel.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"
#include "solver/forward_model.h"

namespace fro::solver::detail {

// One pupil sample's ray family for one view, projected onto one plane: pixel coordinates of the
// hit as a homography of the retinal pixel: col = (a . q) / (c . q), row = (b . q) / (c . q),
// q = (col_r, row_r, 1). Valid where c . q > 0 (the ray travels toward the plane) and the plane is
// in front of the sample (`in_front`).
struct PlaneMap {
  double a[3], b[3], c[3];
  bool in_front = true;

  bool map(double col_r, double row_r, double* col, double* row) const {
    const double w = c[0] * col_r + c[1] * row_r + c[2];
    if (!(w > 0) || !in_front) return false;
    const double inv = 1.0 / w;
    *col = (a[0] * col_r + a[1] * row_r + a[2]) * inv;
    *row = (b[0] * col_r + b[1] * row_r + b[2]) * inv;
    return true;
  }
};

// The map for pupil sample s of `view` onto a plane at depth_d sampled as `plane`.
PlaneMap make_plane_map(const View& view, const optics::PupilSample& s, const optics::ImageSampling& retina,
                        double depth_d, const optics::ImageSampling& plane);

// Bilinear interpolation on a W x H image with pixel centres at integers: a hit inside the image's
// extent [-0.5, W - 0.5] x [-0.5, H - 0.5] reads the clamped bilinear value; outside it reads 0
// (the panel is black beyond its edge).
struct BilinearTap {
  std::int32_t index = -1;  // top-left pixel; -1: outside (no contribution)
  std::int32_t step_x = 0;  // 1, or 0 for one-pixel-wide images
  std::int32_t step_y = 0;  // W, or 0 for one-pixel-high images
  float fx = 0, fy = 0;     // weights of the right and lower neighbours
};

inline BilinearTap bilinear_tap(double col, double row, int width, int height) {
  BilinearTap t;
  if (!(col >= -0.5 && col <= width - 0.5 && row >= -0.5 && row <= height - 0.5)) return t;
  // Plain comparisons, not std::fmin/fmax: those are libm calls here (NaN semantics), about 4 % of
  // a fast-model solve's samples in perf; NaN cannot reach this line (the range test refuses it).
  const double c = col < 0.0 ? 0.0 : (col > width - 1.0 ? width - 1.0 : col);
  const double r = row < 0.0 ? 0.0 : (row > height - 1.0 ? height - 1.0 : row);
  int c0 = static_cast<int>(c), r0 = static_cast<int>(r);
  if (c0 > width - 2) c0 = width > 1 ? width - 2 : 0;
  if (r0 > height - 2) r0 = height > 1 ? height - 2 : 0;
  t.index = r0 * width + c0;
  t.step_x = width > 1 ? 1 : 0;
  t.step_y = height > 1 ? width : 0;
  t.fx = width > 1 ? static_cast<float>(c - c0) : 0.f;
  t.fy = height > 1 ? static_cast<float>(r - r0) : 0.f;
  return t;
}

inline float sample_bilinear(const float* img, const BilinearTap& t) {
  if (t.index < 0) return 0.f;
  const float* p = img + t.index;
  const float top = p[0] + t.fx * (p[t.step_x] - p[0]);
  const float bot = p[t.step_y] + t.fx * (p[t.step_y + t.step_x] - p[t.step_y]);
  return top + t.fy * (bot - top);
}

inline void splat_bilinear(float* img, const BilinearTap& t, float value) {
  if (t.index < 0) return;
  float* p = img + t.index;
  const float w00 = (1 - t.fx) * (1 - t.fy), w01 = t.fx * (1 - t.fy), w10 = (1 - t.fx) * t.fy, w11 = t.fx * t.fy;
  p[0] += w00 * value;
  p[t.step_x] += w01 * value;
  p[t.step_y] += w10 * value;
  p[t.step_y + t.step_x] += w11 * value;
}

// The fast model's blur kernel: the footprint of the view's pupil samples on `layer` for its focus,
// at gaze 0. Sample s lands at tangent offset s (d_layer - focus), splatted bilinearly into a square
// of layer pixels centred on the anchor; empty outer rings are trimmed (a pinhole gives 1 x 1).
// Applied as a correlation with zero borders: out(r, c) = sum k(i, j) src(r + i - half, c + j - half).
struct DiskKernel {
  int size = 1;                   // odd; size x size, row-major
  std::vector<float> weights{1.f};
  int half() const { return size / 2; }
};
DiskKernel disk_blur_kernel(const View& view, const optics::Layer& layer);
// The fast model blurs with kernels of at most this many non-zero weights by direct sparse sums over
// the layer pixels its warps read; larger ones go to cv::filter2D (a DFT) over the whole layer.
inline constexpr std::size_t kFastModelMaxDirectTaps = 256;

// All pixel indices of a sampling, 0..W*H-1.
std::vector<std::int32_t> all_pixels(const optics::ImageSampling& s);

}  // namespace fro::solver::detail
