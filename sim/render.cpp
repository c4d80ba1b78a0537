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
// integers); zero outside the image (the panel's light ends at its edge).
inline float bilinear_zero(const cv::Mat& img, double x, double y) {
  const double fx0 = std::floor(x), fy0 = std::floor(y);
  const int x0 = static_cast<int>(fx0), y0 = static_cast<int>(fy0);
  if (x0 < -1 || y0 < -1 || x0 >= img.cols || y0 >= img.rows) return 0.0f;
  const float ax = static_cast<float>(x - fx0), ay = static_cast<float>(y - fy0);
  auto at = [&](int xx, int yy) -> float {
    if (xx < 0 || yy < 0 || xx >= img.cols || yy >= img.rows) return 0.0f;
    return img.ptr<float>(yy)[xx];
  };
  if (x0 >= 0 && y0 >= 0 && x0 + 1 < img.cols && y0 + 1 < img.rows) {
    const float* r0 = img.ptr<float>(y0) + x0;
    const float* r1 = img.ptr<float>(y0 + 1) + x0;
    const float top = r0[0] + ax * (r0[1] - r0[0]);
    const float bottom = r1[0] + ax * (r1[1] - r1[0]);
    return top + ay * (bottom - top);
  }
  const float top = at(x0, y0) + ax * (at(x0 + 1, y0) - at(x0, y0));
  const float bottom = at(x0, y0 + 1) + ax * (at(x0 + 1, y0 + 1) - at(x0, y0 + 1));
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
// correlates, so dst(x) = sum_k K(k) src(x + k - anchor) = mean over samples of bilinear(src, x + delta_s).
cv::Mat footprint_kernel(const RenderLayer& L, const cv::Matx23d& A, const optics::ViewerModel& cam, const Geometry& g,
                         double focus_d, const std::vector<optics::PupilSample>& samples, cv::Point* anchor) {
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
    deltas.push_back(apply(A, app.x, app.y) - x0);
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

void render_fast(const std::vector<RenderLayer>& layers, const optics::ViewerModel& cam, const optics::ImageSampling& sensor,
                 const Geometry& g, double focus_d, const cv::Rect& region,
                 const std::vector<optics::PupilSample>& samples, cv::Mat& out) {
  for (const RenderLayer& L : layers) {
    std::array<cv::Mat, 3> planes;
    cv::split(L.nits, planes.data());
    std::array<cv::Mat, 3> blurred;
    for (int p = 0; p < 3; ++p) {
      cv::Point anchor;
      const cv::Mat K = footprint_kernel(L, L.apparent_to_panel[p], cam, g, focus_d, samples, &anchor);
      if (K.total() == 1) {
        blurred[p] = planes[p];
      } else {
        cv::filter2D(planes[p], blurred[p], CV_32F, K, anchor, 0.0, cv::BORDER_CONSTANT);
      }
    }
    const double d = L.depth_d;
    const double along = 1.0 - g.P.z() * d;
    if (!(along > 0)) continue;  // the plane stands behind the pupil: it cannot be seen
    const optics::Vec3 c0 = g.R.col(0), c1 = g.R.col(1), c2 = g.R.col(2);
#pragma omp parallel for schedule(static)
    for (int row = 0; row < region.height; ++row) {
      float* o = out.ptr<float>(row);
      const double v = sensor.v_of_row(region.y + row);
      const optics::Vec3 base = v * c1 + c2;
      for (int col = 0; col < region.width; ++col) {
        const double u = sensor.u_of_col(region.x + col);
        const optics::Vec3 D = u * c0 + base;  // R (u, v, 1): the chief ray's direction
        if (!(D.z() > 0)) continue;
        const double tu = g.P.x() * d + along * D.x() / D.z();
        const double tv = g.P.y() * d + along * D.y() / D.z();
        const double ac = L.sampling.col_of_u(tu), ar = L.sampling.row_of_v(tv);
        for (int p = 0; p < 3; ++p) {
          const cv::Point2d x = apply(L.apparent_to_panel[p], ac, ar);
          o[3 * col + p] += bilinear_zero(blurred[p], x.x, x.y);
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
            acc[p] += bilinear_zero(planes[j][p], x.x, x.y);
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
               int pupil_samples_per_side) {
  const optics::Gaze gaze{view.camera_turn_deg, 0.0};
  const Geometry g{optics::gaze_rotation(gaze), optics::pupil_centre(camera, gaze)};
  const auto samples = optics::pupil_samples(camera.pupil_radius_m, pupil_samples_per_side);
  cv::Mat out = cv::Mat::zeros(region.height, region.width, CV_32FC3);
  if (mode == RenderMode::kFast) {
    render_fast(layers, camera, sensor, g, view.focus_d, region, samples, out);
  } else {
    render_trace(layers, camera, sensor, g, view.focus_d, region, samples, out);
  }
  return out;
}

}  // namespace fro::sim::internal
