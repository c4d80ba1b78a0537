#include "calib/detect.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <opencv2/imgproc.hpp>

namespace fro::calib {

namespace {

Status check_image(const cv::Mat& image) {
  if (image.empty()) return InvalidArgument("detect: the image is empty");
  if (image.type() != CV_32FC1)
    return InvalidArgument("detect: images must be CV_32FC1, got OpenCV type " + std::to_string(image.type()));
  return Status::Ok();
}

// Median and robust rms (1.4826 MAD) of a subsample of the image: the background and its noise,
// since marks cover a small part of the frame.
void background(const cv::Mat& image, double* median, double* rms) {
  std::vector<float> v;
  const int step = std::max(1, static_cast<int>(std::sqrt(image.total() / 20000.0)));
  for (int y = 0; y < image.rows; y += step) {
    const float* row = image.ptr<float>(y);
    for (int x = 0; x < image.cols; x += step) v.push_back(row[x]);
  }
  auto mid = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  *median = *mid;
  for (float& x : v) x = std::abs(x - static_cast<float>(*median));
  std::nth_element(v.begin(), mid, v.end());
  *rms = 1.4826 * *mid;
}

double window_weight(double i, double c, double half_width) {
  return std::clamp(half_width + 0.5 - std::abs(i - c), 0.0, 1.0);
}

// Removes a background level from a profile: the mean of `band` samples at each end.
void remove_level(std::vector<double>& p, int band) {
  if (static_cast<int>(p.size()) < 2 * band + 1) return;
  double s = 0;
  for (int i = 0; i < band; ++i) s += p[static_cast<size_t>(i)] + p[p.size() - 1 - static_cast<size_t>(i)];
  const double level = s / (2 * band);
  for (double& x : p) x -= level;
}

}  // namespace

double windowed_centroid_1d(const std::vector<double>& p, double start, double half_width) {
  double c = start;
  for (int it = 0; it < 50; ++it) {
    double sw = 0, swx = 0;
    const int lo = std::max(0, static_cast<int>(std::floor(c - half_width - 1)));
    const int hi = std::min(static_cast<int>(p.size()) - 1, static_cast<int>(std::ceil(c + half_width + 1)));
    for (int i = lo; i <= hi; ++i) {
      const double w = window_weight(i, c, half_width) * p[static_cast<size_t>(i)];
      sw += w;
      swx += w * i;
    }
    if (!(sw > 0)) return start;
    const double next = swx / sw;
    if (std::abs(next - c) < 1e-7) return next;
    c = next;
  }
  return c;
}

Status validate(const CrossDetectOptions& o) {
  if (!std::isfinite(o.arm_length_px) || o.arm_length_px < 4)
    return InvalidArgument("cross detection: arm_length_px must be >= 4, got " + std::to_string(o.arm_length_px));
  if (!std::isfinite(o.line_width_px) || o.line_width_px <= 0 || o.line_width_px > o.arm_length_px / 2)
    return InvalidArgument("cross detection: line_width_px must be in (0, arm_length_px / 2], got " + std::to_string(o.line_width_px));
  if (o.guess && (!std::isfinite(o.guess->x) || !std::isfinite(o.guess->y)))
    return InvalidArgument("cross detection: the guess is not finite");
  return Status::Ok();
}

Result<CrossDetection> detect_cross(const cv::Mat& image, const CrossDetectOptions& o) {
  FRO_RETURN_IF_ERROR(check_image(image));
  FRO_RETURN_IF_ERROR(validate(o));
  double bg = 0, noise = 0;
  background(image, &bg, &noise);
  const double L = o.arm_length_px, w = o.line_width_px;
  const int half_win = static_cast<int>(std::ceil(2.0 * w + 6));  // the profile's half extent
  const double centroid_half = 1.5 * w + 2;
  const double gap = 1.5 * w + 2;  // rows this close to the centre carry the other bar

  cv::Point2d c;
  {
    // Coarse: the column and row of the strongest bars (sums over the search region).
    cv::Rect search(0, 0, image.cols, image.rows);
    if (o.guess) {
      const int r = static_cast<int>(std::ceil(2.0 * L));
      search = cv::Rect(static_cast<int>(o.guess->x) - r, static_cast<int>(o.guess->y) - r, 2 * r + 1, 2 * r + 1) &
               cv::Rect(0, 0, image.cols, image.rows);
      if (search.area() == 0) return NotFound("cross detection: the guess lies outside the image");
    }
    cv::Mat roi = image(search) - bg, cols, rows;
    cv::reduce(roi, cols, 0, cv::REDUCE_SUM, CV_64F);
    cv::reduce(roi, rows, 1, cv::REDUCE_SUM, CV_64F);
    const int k = std::max(1, static_cast<int>(std::round(w))) | 1;
    cv::blur(cols, cols, cv::Size(k, 1));
    cv::blur(rows, rows, cv::Size(1, k));
    cv::Point px, py;
    cv::minMaxLoc(cols, nullptr, nullptr, nullptr, &px);
    cv::minMaxLoc(rows, nullptr, nullptr, nullptr, &py);
    c = {double(search.x + px.x), double(search.y + py.y)};
  }

  double contrast = 0, width = 0;
  auto second_moment = [](const std::vector<double>& p, double c) {
    double s0 = 0, s2 = 0;
    for (size_t i = 0; i < p.size(); ++i) s0 += p[i], s2 += p[i] * (i - c) * (i - c);
    return s0 > 0 ? s2 / s0 : 0.0;
  };
  for (int pass = 0; pass < 3; ++pass) {
    const int x0 = static_cast<int>(std::lround(c.x)), y0 = static_cast<int>(std::lround(c.y));
    const int arm = static_cast<int>(std::floor(0.9 * L));
    if (x0 - std::max(arm, half_win) < 0 || y0 - std::max(arm, half_win) < 0 || x0 + std::max(arm, half_win) >= image.cols ||
        y0 + std::max(arm, half_win) >= image.rows)
      return NotFound("cross detection: the cross near (" + std::to_string(x0) + ", " + std::to_string(y0) +
                      ") is cut by the image border");
    // Vertical bar: column profile summed over the rows of its arms, away from the centre.
    std::vector<double> px(static_cast<size_t>(2 * half_win + 1), 0.0), py(px.size(), 0.0);
    int n_rows = 0, n_cols = 0;
    for (int dy = -arm; dy <= arm; ++dy) {
      if (std::abs(dy) < gap) continue;
      const float* row = image.ptr<float>(y0 + dy);
      for (int i = 0; i <= 2 * half_win; ++i) px[static_cast<size_t>(i)] += row[x0 - half_win + i] - bg;
      ++n_rows;
    }
    for (int dx = -arm; dx <= arm; ++dx) {
      if (std::abs(dx) < gap) continue;
      for (int i = 0; i <= 2 * half_win; ++i) py[static_cast<size_t>(i)] += image.at<float>(y0 - half_win + i, x0 + dx) - bg;
      ++n_cols;
    }
    remove_level(px, 3);
    remove_level(py, 3);
    const double peak_x = *std::max_element(px.begin(), px.end()), peak_y = *std::max_element(py.begin(), py.end());
    // A bar must stand clear of the summed noise.
    if (!(peak_x > 6 * noise * std::sqrt(n_rows)) || !(peak_y > 6 * noise * std::sqrt(n_cols)))
      return NotFound("cross detection: no cross stands out of the noise near (" + std::to_string(x0) + ", " +
                      std::to_string(y0) + ")");
    const double cx = windowed_centroid_1d(px, c.x - (x0 - half_win), centroid_half);
    const double cy = windowed_centroid_1d(py, c.y - (y0 - half_win), centroid_half);
    c = {x0 - half_win + cx, y0 - half_win + cy};
    contrast = 0.5 * (peak_x / n_rows + peak_y / n_cols);
    width = std::sqrt(std::max(0.0, 0.5 * (second_moment(px, cx) + second_moment(py, cy))));
  }
  return CrossDetection{c, contrast, noise, width};
}

Status validate(const DotDetectOptions& o) {
  if (!std::isfinite(o.sigma_px) || o.sigma_px < 0.5 || o.sigma_px > 100)
    return InvalidArgument("dot detection: sigma_px must be 0.5 .. 100, got " + std::to_string(o.sigma_px));
  if (!(o.min_contrast > 0 && o.min_contrast < 1))
    return InvalidArgument("dot detection: min_contrast must be in (0, 1), got " + std::to_string(o.min_contrast));
  if (!std::isfinite(o.min_separation_px) || o.min_separation_px < 0)
    return InvalidArgument("dot detection: min_separation_px must be >= 0");
  return Status::Ok();
}

Result<std::vector<DotDetection>> detect_dots(const cv::Mat& image, const DotDetectOptions& o) {
  FRO_RETURN_IF_ERROR(check_image(image));
  FRO_RETURN_IF_ERROR(validate(o));
  double bg = 0, noise = 0;
  background(image, &bg, &noise);
  cv::Mat smooth;
  cv::GaussianBlur(image - bg, smooth, cv::Size(0, 0), o.sigma_px);
  double max_value = 0;
  cv::minMaxLoc(smooth, nullptr, &max_value);
  const double threshold = std::max(o.min_contrast * max_value, 8.0 * noise / (2.0 * std::sqrt(3.14159) * o.sigma_px));
  const int k = 2 * static_cast<int>(std::ceil(o.sigma_px)) + 1;
  cv::Mat dilated;
  cv::dilate(smooth, dilated, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)));

  std::vector<DotDetection> peaks;
  for (int y = 0; y < smooth.rows; ++y) {
    const float* s = smooth.ptr<float>(y);
    const float* d = dilated.ptr<float>(y);
    for (int x = 0; x < smooth.cols; ++x)
      if (s[x] >= threshold && s[x] >= d[x]) peaks.push_back({{double(x), double(y)}, s[x]});
  }
  std::sort(peaks.begin(), peaks.end(), [](const DotDetection& a, const DotDetection& b) { return a.peak > b.peak; });
  const double sep = o.min_separation_px > 0 ? o.min_separation_px : 4.0 * o.sigma_px;
  std::vector<DotDetection> kept;
  for (const DotDetection& p : peaks) {
    bool near = false;
    for (const DotDetection& q : kept) near = near || cv::norm(p.centre - q.centre) < sep;
    if (!near) kept.push_back(p);
  }

  // Refine: a 2-D fractional-window centroid over the dot, its level taken from a ring around it.
  const double half = 2.5 * o.sigma_px;
  const int reach = static_cast<int>(std::ceil(half)) + 4;
  std::vector<DotDetection> out;
  for (const DotDetection& p : kept) {
    cv::Point2d c = p.centre;
    bool inside = true;
    for (int it = 0; it < 20 && inside; ++it) {
      const int x0 = static_cast<int>(std::lround(c.x)), y0 = static_cast<int>(std::lround(c.y));
      if (x0 - reach < 0 || y0 - reach < 0 || x0 + reach >= image.cols || y0 + reach >= image.rows) {
        inside = false;
        break;
      }
      double ring = 0;
      int n_ring = 0;
      for (int dy = -reach; dy <= reach; ++dy)
        for (int dx = -reach; dx <= reach; ++dx)
          if (std::max(std::abs(dx), std::abs(dy)) >= reach - 2) ring += image.at<float>(y0 + dy, x0 + dx), ++n_ring;
      const double level = ring / n_ring;
      double sw = 0, sx = 0, sy = 0;
      for (int dy = -reach; dy <= reach; ++dy) {
        const double wy = window_weight(y0 + dy, c.y, half);
        if (wy == 0) continue;
        const float* row = image.ptr<float>(y0 + dy);
        for (int dx = -reach; dx <= reach; ++dx) {
          const double wgt = wy * window_weight(x0 + dx, c.x, half) * (row[x0 + dx] - level);
          sw += wgt;
          sx += wgt * (x0 + dx);
          sy += wgt * (y0 + dy);
        }
      }
      if (!(sw > 0)) {
        inside = false;
        break;
      }
      const cv::Point2d next(sx / sw, sy / sw);
      const bool done = cv::norm(next - c) < 1e-6;
      c = next;
      if (done) break;
    }
    if (inside && cv::norm(c - p.centre) < half) out.push_back({c, p.peak});
  }
  return out;
}

namespace {
// Nearest detection to `p` within `tolerance`, or -1.
int nearest(const std::vector<DotDetection>& d, cv::Point2d p, double tolerance) {
  int best = -1;
  double best_d = tolerance;
  for (size_t i = 0; i < d.size(); ++i) {
    const double dist = cv::norm(d[i].centre - p);
    if (dist < best_d) best_d = dist, best = static_cast<int>(i);
  }
  return best;
}
double median(std::vector<double> v) {
  if (v.empty()) return 0;
  auto mid = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}
}  // namespace

GridMatch match_grid(const std::vector<DotDetection>& detections, const std::vector<cv::Point2d>& predicted, double pitch) {
  GridMatch m;
  m.observed.assign(predicted.size(), std::nullopt);
  if (detections.empty() || predicted.empty() || !(pitch > 0)) {
    m.unmatched_detections = static_cast<int>(detections.size());
    return m;
  }
  // 1. The translation: the median offset from each detection to its nearest predicted dot.
  std::vector<double> dx, dy;
  for (const DotDetection& d : detections) {
    double best = 1e300;
    cv::Point2d off;
    for (const cv::Point2d& p : predicted) {
      const double dist = cv::norm(d.centre - p);
      if (dist < best) best = dist, off = d.centre - p;
    }
    dx.push_back(off.x);
    dy.push_back(off.y);
  }
  const cv::Point2d shift(median(dx), median(dy));
  // 2. An affine map from the matches within half a pitch, then 3. the final matching.
  cv::Matx23d A(1, 0, shift.x, 0, 1, shift.y);
  for (int round = 0; round < 2; ++round) {
    const double tol = round == 0 ? 0.5 * pitch : 0.35 * pitch;
    std::vector<cv::Point2d> src, dst;
    for (const cv::Point2d& p : predicted) {
      const cv::Point2d q(A(0, 0) * p.x + A(0, 1) * p.y + A(0, 2), A(1, 0) * p.x + A(1, 1) * p.y + A(1, 2));
      const int i = nearest(detections, q, tol);
      if (i >= 0) src.push_back(p), dst.push_back(detections[static_cast<size_t>(i)].centre);
    }
    if (src.size() < 6) break;
    cv::Mat X(static_cast<int>(src.size()), 3, CV_64F), Y(static_cast<int>(src.size()), 2, CV_64F);
    for (size_t i = 0; i < src.size(); ++i) {
      X.at<double>(static_cast<int>(i), 0) = src[i].x;
      X.at<double>(static_cast<int>(i), 1) = src[i].y;
      X.at<double>(static_cast<int>(i), 2) = 1;
      Y.at<double>(static_cast<int>(i), 0) = dst[i].x;
      Y.at<double>(static_cast<int>(i), 1) = dst[i].y;
    }
    cv::Mat sol;
    if (!cv::solve(X, Y, sol, cv::DECOMP_SVD)) break;
    A = cv::Matx23d(sol.at<double>(0, 0), sol.at<double>(1, 0), sol.at<double>(2, 0), sol.at<double>(0, 1),
                    sol.at<double>(1, 1), sol.at<double>(2, 1));
  }
  std::vector<bool> used(detections.size(), false);
  for (size_t k = 0; k < predicted.size(); ++k) {
    const cv::Point2d& p = predicted[k];
    const cv::Point2d q(A(0, 0) * p.x + A(0, 1) * p.y + A(0, 2), A(1, 0) * p.x + A(1, 1) * p.y + A(1, 2));
    const int i = nearest(detections, q, 0.25 * pitch);
    if (i >= 0 && !used[static_cast<size_t>(i)]) {
      used[static_cast<size_t>(i)] = true;
      m.observed[k] = detections[static_cast<size_t>(i)].centre;
      ++m.matched;
    }
  }
  m.unmatched_detections = static_cast<int>(std::count(used.begin(), used.end(), false));
  return m;
}

}  // namespace fro::calib
