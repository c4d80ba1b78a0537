// The light that reaches the camera's sensor (optics.md's thin-lens viewer, the camera turned by the
// stage about its true axis). Two renderers:
//   kRayTrace: per sensor pixel, a ray from every pupil sample toward the pixel's conjugate point at
//     the focus distance, hitting every layer plane; bilinear on the panel's light; the mean.
//   kFast: per layer and colour plane, the pupil footprint of the sensor's centre pixel, mapped into
//     panel pixels, is a sum of shifted bilinear taps: a small convolution kernel. The panel's light
//     is convolved with it once (at panel resolution), then every sensor pixel samples the blurred
//     panel where its chief ray lands (exact homography and colour mapping per pixel). The footprint
//     varies slowly across the field (docs/SIM.md measures the difference from kRayTrace).
#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "sim/rig_internal.h"

namespace fro::sim::internal {

namespace {

// Bilinear sample of a single-channel float image at continuous pixel coordinates (pixel centres at
// integers), with the project's layer-edge convention (solver/ray_geometry.h): inside the image's
// extent [-0.5, W - 0.5] x [-0.5, H - 0.5] the clamped bilinear value, outside 0 (the panel is black
// beyond its edge).
inline float bilinear_edge(const cv::Mat& img, double x, double y) {
  if (!(x >= -0.5 && x <= img.cols - 0.5 && y >= -0.5 && y <= img.rows - 0.5)) return 0.0f;
  x = std::clamp(x, 0.0, img.cols - 1.0);
  y = std::clamp(y, 0.0, img.rows - 1.0);
  const int x0 = std::min(static_cast<int>(x), std::max(img.cols - 2, 0));
  const int y0 = std::min(static_cast<int>(y), std::max(img.rows - 2, 0));
  const int x1 = std::min(x0 + 1, img.cols - 1), y1 = std::min(y0 + 1, img.rows - 1);
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const float* r0 = img.ptr<float>(y0);
  const float* r1 = img.ptr<float>(y1);
  const float top = r0[x0] + ax * (r0[x1] - r0[x0]);
  const float bottom = r1[x0] + ax * (r1[x1] - r1[x0]);
  return top + ay * (bottom - top);
}

struct Geometry {
  optics::Mat3 R;
  optics::Vec3 P;
};

inline cv::Point2d apply(const cv::Matx23d& A, double x, double y) {
  return {A(0, 0) * x + A(0, 1) * y + A(0, 2), A(1, 0) * x + A(1, 1) * y + A(1, 2)};
}

// Where a ray lands on a layer, in the layer's nominal pixel coordinates (the apparent position).
inline bool land(const optics::Ray& ray, const RenderLayer& L, cv::Point2d* apparent) {
  optics::Tangent t;
  if (!optics::hit_plane(ray, L.depth_d, &t)) return false;
  apparent->x = L.sampling.col_of_u(t.u);
  apparent->y = L.sampling.row_of_v(t.v);
  return true;
}

// The defocus kernel of one colour plane of one layer, for the sensor's centre pixel: filter2D
// correlates, so dst(x) = sum_k K(k) src(x + k - anchor) = mean over samples of bilinear(src, x + delta_s),
// exactly the ray trace's value wherever the footprint equals the centre pixel's.
// `factor`: the kernel acts on the panel upsampled by this factor (upsample_bilinear).
cv::Mat footprint_kernel(const RenderLayer& L, const cv::Matx23d& A, const optics::ViewerModel& cam, const Geometry& g,
                         double focus_d, const std::vector<optics::PupilSample>& samples, int factor,
                         cv::Point* anchor) {
  cv::Point2d app0;
  const optics::Ray chief = optics::retinal_ray(cam, g.R, g.P, 0.0, 0.0, focus_d, {0.0, 0.0});
  if (!land(chief, L, &app0)) {
    *anchor = {0, 0};
    return cv::Mat::ones(1, 1, CV_32F);
  }
  const cv::Point2d x0 = apply(A, app0.x, app0.y);
  std::vector<cv::Point2d> deltas;
  deltas.reserve(samples.size());
  for (const auto& s : samples) {
    cv::Point2d app;
    if (!land(optics::retinal_ray(cam, g.R, g.P, 0.0, 0.0, focus_d, s), L, &app)) continue;
    deltas.push_back((apply(A, app.x, app.y) - x0) * factor);
  }
  if (deltas.empty()) deltas.push_back({0, 0});
  int min_x = 0, max_x = 0, min_y = 0, max_y = 0;
  for (const auto& d : deltas) {
    min_x = std::min(min_x, static_cast<int>(std::floor(d.x)));
    max_x = std::max(max_x, static_cast<int>(std::floor(d.x)) + 1);
    min_y = std::min(min_y, static_cast<int>(std::floor(d.y)));
    max_y = std::max(max_y, static_cast<int>(std::floor(d.y)) + 1);
  }
  cv::Mat K = cv::Mat::zeros(max_y - min_y + 1, max_x - min_x + 1, CV_64F);
  const double w = 1.0 / deltas.size();
  for (const auto& d : deltas) {
    const double fx = std::floor(d.x), fy = std::floor(d.y);
    const int ix = static_cast<int>(fx) - min_x, iy = static_cast<int>(fy) - min_y;
    const double ax = d.x - fx, ay = d.y - fy;
    K.at<double>(iy, ix) += w * (1 - ax) * (1 - ay);
    K.at<double>(iy, ix + 1) += w * ax * (1 - ay);
    K.at<double>(iy + 1, ix) += w * (1 - ax) * ay;
    K.at<double>(iy + 1, ix + 1) += w * ax * ay;
  }
  *anchor = {-min_x, -min_y};
  cv::Mat K32;
  K.convertTo(K32, CV_32F);
  return K32;
}

// The panel's light upsampled by `factor` with its own bilinear interpolant (sample i at i / factor),
// so that bilinear interpolation on the fine grid reproduces bilinear interpolation on the panel
// exactly: (W - 1) factor + 1 samples per row.
cv::Mat upsample_bilinear(const cv::Mat& src, int factor) {
  if (factor == 1 || src.cols < 2 || src.rows < 2) return src;
  const int W = src.cols, H = src.rows;
  const int w2 = (W - 1) * factor + 1, h2 = (H - 1) * factor + 1;
  // Per fine column: the left panel sample and the weight of the right one (the last fine column
  // takes the last pair with weight 1).
  std::vector<int> left(w2);
  std::vector<float> weight(w2);
  for (int x = 0; x < w2; ++x) {
    left[x] = std::min(x / factor, W - 2);
    weight[x] = static_cast<float>(x - left[x] * factor) / static_cast<float>(factor);
  }
  cv::Mat rows(H, w2, CV_32F);
  for (int y = 0; y < H; ++y) {
    const float* in = src.ptr<float>(y);
    float* out = rows.ptr<float>(y);
    for (int x = 0; x < w2; ++x) out[x] = in[left[x]] + weight[x] * (in[left[x] + 1] - in[left[x]]);
  }
  cv::Mat out(h2, w2, CV_32F);
  for (int y = 0; y < h2; ++y) {
    const int i = std::min(y / factor, H - 2);
    const float a = static_cast<float>(y - i * factor) / static_cast<float>(factor);
    const float* r0 = rows.ptr<float>(i);
    const float* r1 = rows.ptr<float>(i + 1);
    float* o = out.ptr<float>(y);
    for (int x = 0; x < w2; ++x) o[x] = r0[x] + a * (r1[x] - r0[x]);
  }
  return out;
}

// A blurred colour plane on the fine grid, for the hot loop: one bounds check (the edge convention of
// bilinear_edge, in panel pixels), clamping, and a replicated last row and column so that the
// right-hand neighbour always exists.
struct BlurredPlane {
  cv::Mat data;
  const float* base = nullptr;
  size_t stride = 0;  // floats per row
  float panel_w = 0, panel_h = 0;  // panel size in pixels
  float factor = 1, max_x = 0, max_y = 0;

  inline float sample(float x, float y) const {
    if (!(x >= -0.5f && x <= panel_w - 0.5f && y >= -0.5f && y <= panel_h - 0.5f)) return 0.0f;
    const float px = std::clamp(x * factor, 0.0f, max_x), py = std::clamp(y * factor, 0.0f, max_y);
    const int ix = static_cast<int>(px), iy = static_cast<int>(py);
    const float ax = px - ix, ay = py - iy;
    const float* r0 = base + iy * stride + ix;
    const float* r1 = r0 + stride;
    const float top = r0[0] + ax * (r0[1] - r0[0]);
    const float bottom = r1[0] + ax * (r1[1] - r1[0]);
    return top + ay * (bottom - top);
  }
};

void render_fast(const std::vector<RenderLayer>& layers, const optics::ViewerModel& cam, const optics::ImageSampling& sensor,
                 const Geometry& g, double focus_d, const cv::Rect& region,
                 const std::vector<optics::PupilSample>& samples, int oversampling, cv::Mat& out) {
  for (const RenderLayer& L : layers) {
    std::array<cv::Mat, 3> planes;
    cv::split(L.nits, planes.data());
    std::array<BlurredPlane, 3> blurred;
    for (int p = 0; p < 3; ++p) {
      cv::Point anchor;
      const cv::Mat K = footprint_kernel(L, L.apparent_to_panel[p], cam, g, focus_d, samples, oversampling, &anchor);
      // In focus the kernel is one tap at the anchor: the panel itself, at its own resolution, is exact.
      const bool single_tap = cv::countNonZero(K > 1e-7f) == 1 && K.at<float>(anchor) > 1.0f - 1e-5f;
      const int factor = single_tap ? 1 : oversampling;
      const cv::Mat fine = upsample_bilinear(planes[p], factor);
      BlurredPlane& bp = blurred[p];
      // One extra column and row, replicated, so the hot loop's right-hand neighbour always exists.
      bp.data.create(fine.rows + 1, fine.cols + 1, CV_32F);
      cv::Mat inner = bp.data(cv::Rect(0, 0, fine.cols, fine.rows));
      if (single_tap) {
        fine.copyTo(inner);
      } else {
        cv::filter2D(fine, inner, CV_32F, K, anchor, 0.0, cv::BORDER_CONSTANT);
      }
      inner.col(fine.cols - 1).copyTo(bp.data(cv::Rect(fine.cols, 0, 1, fine.rows)));
      bp.data.row(fine.rows - 1).copyTo(bp.data.row(fine.rows));
      bp.base = bp.data.ptr<float>(0);
      bp.stride = bp.data.step1();
      bp.panel_w = static_cast<float>(planes[p].cols);
      bp.panel_h = static_cast<float>(planes[p].rows);
      bp.factor = static_cast<float>(factor);
      bp.max_x = static_cast<float>(fine.cols - 1);
      bp.max_y = static_cast<float>(fine.rows - 1);
    }
    const double d = L.depth_d;
    const double along = 1.0 - g.P.z() * d;
    if (!(along > 0)) continue;  // the plane stands behind the pupil: it cannot be seen
    // Sensor column -> layer apparent pixel along one row is a 1-D projective map: with the chief
    // direction D = R (u, v, 1) linear in the column, the layer column is (a + b col) / (c + e col).
    const optics::Vec3 c0 = g.R.col(0), c1 = g.R.col(1), c2 = g.R.col(2);
    const double du = sensor.tangent_span_x() / sensor.width;  // u per sensor column
    const double u0 = sensor.u_of_col(region.x);
    const double sx = L.sampling.width / L.sampling.tangent_span_x(), ox = L.sampling.col_of_u(0.0);
    const double sy = -L.sampling.height / L.sampling.tangent_span_y(), oy = L.sampling.row_of_v(0.0);
    std::array<std::array<float, 6>, 3> A;
    for (int p = 0; p < 3; ++p)
      for (int k = 0; k < 6; ++k) A[p][k] = static_cast<float>(L.apparent_to_panel[p](k / 3, k % 3));
#pragma omp parallel for schedule(static)
    for (int row = 0; row < region.height; ++row) {
      float* o = out.ptr<float>(row);
      const double v = sensor.v_of_row(region.y + row);
      const optics::Vec3 base = u0 * c0 + v * c1 + c2;  // D at the region's first column
      const optics::Vec3 step = du * c0;
      // Layer apparent column = ox + sx (Px d + along Dx / Dz), likewise the row: numerators and the
      // denominator are linear in the column index.
      const double nx0 = ox * base.z() + sx * (g.P.x() * d * base.z() + along * base.x());
      const double nxs = ox * step.z() + sx * (g.P.x() * d * step.z() + along * step.x());
      const double ny0 = oy * base.z() + sy * (g.P.y() * d * base.z() + along * base.y());
      const double nys = oy * step.z() + sy * (g.P.y() * d * step.z() + along * step.y());
      for (int col = 0; col < region.width; ++col) {
        const double dz = base.z() + col * step.z();
        if (!(dz > 0)) continue;
        const double inv = 1.0 / dz;
        const float ac = static_cast<float>((nx0 + col * nxs) * inv);
        const float ar = static_cast<float>((ny0 + col * nys) * inv);
        for (int p = 0; p < 3; ++p) {
          const float x = A[p][0] * ac + A[p][1] * ar + A[p][2];
          const float y = A[p][3] * ac + A[p][4] * ar + A[p][5];
          o[3 * col + p] += blurred[p].sample(x, y);
        }
      }
    }
  }
}

void render_trace(const std::vector<RenderLayer>& layers, const optics::ViewerModel& cam,
                  const optics::ImageSampling& sensor, const Geometry& g, double focus_d, const cv::Rect& region,
                  const std::vector<optics::PupilSample>& samples, cv::Mat& out) {
  std::vector<std::array<cv::Mat, 3>> planes(layers.size());
  for (size_t j = 0; j < layers.size(); ++j) cv::split(layers[j].nits, planes[j].data());
  const float w = 1.0f / static_cast<float>(samples.size());
#pragma omp parallel for schedule(dynamic, 4)
  for (int row = 0; row < region.height; ++row) {
    float* o = out.ptr<float>(row);
    const double v = sensor.v_of_row(region.y + row);
    for (int col = 0; col < region.width; ++col) {
      const double u = sensor.u_of_col(region.x + col);
      float acc[3] = {0, 0, 0};
      for (const auto& s : samples) {
        const optics::Ray ray = optics::retinal_ray(cam, g.R, g.P, u, v, focus_d, s);
        for (size_t j = 0; j < layers.size(); ++j) {
          cv::Point2d app;
          if (!land(ray, layers[j], &app)) continue;
          for (int p = 0; p < 3; ++p) {
            const cv::Point2d x = apply(layers[j].apparent_to_panel[p], app.x, app.y);
            acc[p] += bilinear_edge(planes[j][p], x.x, x.y);
          }
        }
      }
      for (int p = 0; p < 3; ++p) o[3 * col + p] = acc[p] * w;
    }
  }
}

}  // namespace

cv::Mat render(const std::vector<RenderLayer>& layers, const optics::ViewerModel& camera,
               const optics::ImageSampling& sensor, const ViewState& view, const cv::Rect& region, RenderMode mode,
               int pupil_samples_per_side, int oversampling) {
  const optics::Gaze gaze{view.camera_turn_deg, 0.0};
  const Geometry g{optics::gaze_rotation(gaze), optics::pupil_centre(camera, gaze)};
  const auto samples = optics::pupil_samples(camera.pupil_radius_m, pupil_samples_per_side);
  cv::Mat out = cv::Mat::zeros(region.height, region.width, CV_32FC3);
  if (mode == RenderMode::kFast) {
    render_fast(layers, camera, sensor, g, view.focus_d, region, samples, oversampling, out);
  } else {
    render_trace(layers, camera, sensor, g, view.focus_d, region, samples, out);
  }
  return out;
}

}  // namespace fro::sim::internal
