#include "solver/ray_geometry.h"

#include <algorithm>
#include <cmath>
#include <numeric>

namespace fro::solver::detail {

PlaneMap make_plane_map(const View& view, const optics::PupilSample& s, const optics::ImageSampling& retina,
                        double depth_d, const optics::ImageSampling& plane) {
  // Retinal tangents as affine functions of (col, row): u = ku col + u0, v = -kv row + v0.
  const double ku = retina.tangent_span_x() / retina.width;
  const double kv = retina.tangent_span_y() / retina.height;
  const double u0 = (0.5 - retina.width / 2.0) * ku;
  const double v0 = (retina.height / 2.0 - 0.5) * kv;
  const double f = view.focus_d;
  // K maps (col, row, 1) to (u - f sx, v - f sy, 1); M = R K gives the world direction D.
  optics::Mat3 K;
  K << ku, 0, u0 - f * s.sx, 0, -kv, v0 - f * s.sy, 0, 0, 1;
  const optics::Mat3 M = view.rotation * K;
  const optics::Vec3 S = view.pupil + view.rotation * optics::Vec3(s.sx, s.sy, 0);
  const double d = depth_d;
  const double along = 1.0 - S.z() * d;  // (Z - S.z) / Z
  // Tangent on the plane: t = S.xy d + along D.xy / D.z  ->  homogeneous (S.xy d D.z + along D.xy) / D.z.
  // Pixel: col = t.u Wp / span + Wp/2 - 0.5, row = Hp/2 - 0.5 - t.v Hp / span.
  const double cu = plane.width / plane.tangent_span_x(), c0 = plane.width / 2.0 - 0.5;
  const double rv = plane.height / plane.tangent_span_y(), r0 = plane.height / 2.0 - 0.5;
  PlaneMap pm;
  pm.in_front = along > 0;
  for (int k = 0; k < 3; ++k) {
    const double dz = M(2, k);
    const double tu = S.x() * d * dz + along * M(0, k);
    const double tv = S.y() * d * dz + along * M(1, k);
    pm.c[k] = dz;
    pm.a[k] = cu * tu + c0 * dz;
    pm.b[k] = -rv * tv + r0 * dz;
  }
  return pm;
}

DiskKernel disk_blur_kernel(const View& v, const optics::Layer& layer) {
  const double cu = layer.sampling.width / layer.sampling.tangent_span_x();
  const double rv = layer.sampling.height / layer.sampling.tangent_span_y();
  const double dd = layer.depth_d - v.focus_d;
  double reach = 0;
  for (const auto& s : v.samples) reach = std::max({reach, std::abs(s.sx * dd * cu), std::abs(s.sy * dd * rv)});
  const int half = static_cast<int>(std::ceil(reach)) + 1;
  DiskKernel k;
  k.size = 2 * half + 1;
  k.weights.assign(static_cast<size_t>(k.size) * k.size, 0.f);
  auto at = [&](int r, int c) -> float& { return k.weights[static_cast<size_t>(r) * k.size + c]; };
  const float w = 1.f / static_cast<float>(v.samples.size());
  for (const auto& s : v.samples) {
    const double c = half + s.sx * dd * cu, r = half - s.sy * dd * rv;
    const int c0 = static_cast<int>(std::floor(c)), r0 = static_cast<int>(std::floor(r));
    const float fx = static_cast<float>(c - c0), fy = static_cast<float>(r - r0);
    at(r0, c0) += w * (1 - fx) * (1 - fy);
    at(r0, c0 + 1) += w * fx * (1 - fy);
    at(r0 + 1, c0) += w * (1 - fx) * fy;
    at(r0 + 1, c0 + 1) += w * fx * fy;
  }
  // Trim empty outer rings.
  auto ring_empty = [&]() {
    for (int i = 0; i < k.size; ++i)
      if (at(0, i) != 0.f || at(k.size - 1, i) != 0.f || at(i, 0) != 0.f || at(i, k.size - 1) != 0.f) return false;
    return true;
  };
  while (k.size > 1 && ring_empty()) {
    const int n = k.size - 2;
    std::vector<float> inner(static_cast<size_t>(n) * n);
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < n; ++c) inner[static_cast<size_t>(r) * n + c] = at(r + 1, c + 1);
    k.size = n;
    k.weights = std::move(inner);
  }
  return k;
}

std::vector<std::int32_t> all_pixels(const optics::ImageSampling& s) {
  std::vector<std::int32_t> v(static_cast<size_t>(s.pixel_count()));
  std::iota(v.begin(), v.end(), 0);
  return v;
}

}  // namespace fro::solver::detail
