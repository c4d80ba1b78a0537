#include "tools/plot/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"

namespace fro::plot {

namespace {

const cv::Scalar kPalette[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140}, {194, 119, 227}, {127, 127, 127}};

std::string format_tick(double v) {
  char buf[32];
  double a = std::abs(v);
  if (a != 0 && (a < 1e-3 || a >= 1e5)) std::snprintf(buf, sizeof buf, "%.1e", v);
  else if (a >= 100) std::snprintf(buf, sizeof buf, "%.0f", v);
  else std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

// "Nice" tick positions covering [lo, hi].
std::vector<double> ticks(double lo, double hi, int target = 6) {
  std::vector<double> out;
  if (!(hi > lo)) return {lo};
  double raw = (hi - lo) / target;
  double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  }
  for (double t = std::ceil(lo / step) * step; t <= hi + step * 1e-9; t += step) out.push_back(std::abs(t) < step * 1e-9 ? 0 : t);
  return out;
}

void text(cv::Mat& img, const std::string& s, cv::Point p, double scale = 0.45, int align = 0, bool vertical = false) {
  int base = 0;
  cv::Size sz = cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base);
  if (!vertical) {
    if (align == 1) p.x -= sz.width / 2;
    if (align == 2) p.x -= sz.width;
    cv::putText(img, s, p, cv::FONT_HERSHEY_SIMPLEX, scale, {0, 0, 0}, 1, cv::LINE_AA);
    return;
  }
  cv::Mat t(sz.height + base + 4, sz.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(t, s, {2, sz.height + 1}, cv::FONT_HERSHEY_SIMPLEX, scale, {0, 0, 0}, 1, cv::LINE_AA);
  cv::Mat r;
  cv::rotate(t, r, cv::ROTATE_90_COUNTERCLOCKWISE);
  int x0 = p.x - r.cols / 2, y0 = p.y - r.rows / 2;
  cv::Rect roi(x0, y0, r.cols, r.rows);
  roi &= cv::Rect(0, 0, img.cols, img.rows);
  if (roi.area() > 0) r(cv::Rect(roi.x - x0, roi.y - y0, roi.width, roi.height)).copyTo(img(roi));
}

}  // namespace

Result<cv::Mat> render_chart(const Chart& chart) {
  if (chart.width < 200 || chart.height < 150) return InvalidArgument("chart must be at least 200 x 150 px");
  double xlo = std::numeric_limits<double>::infinity(), xhi = -xlo, ylo = xlo, yhi = -xlo;
  auto tx = [&](double x) { return chart.log_x ? std::log10(std::max(x, 1e-300)) : x; };
  for (const auto& s : chart.series) {
    if (s.x.size() != s.y.size()) return InvalidArgument("series '" + s.label + "': x and y differ in length");
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      xlo = std::min(xlo, tx(s.x[i])), xhi = std::max(xhi, tx(s.x[i]));
      ylo = std::min(ylo, s.y[i]), yhi = std::max(yhi, s.y[i]);
    }
  }
  if (!std::isfinite(xlo)) xlo = 0, xhi = 1, ylo = 0, yhi = 1;
  if (xhi - xlo < 1e-12) xlo -= 0.5, xhi += 0.5;
  if (yhi - ylo < 1e-12) ylo -= 0.5, yhi += 0.5;
  const double ypad = 0.05 * (yhi - ylo);
  ylo -= ypad, yhi += ypad;

  cv::Mat img(chart.height, chart.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 70, right = 20, top = 35, bottom = 55;
  const cv::Rect area(left, top, chart.width - left - right, chart.height - top - bottom);
  auto px = [&](double x) { return area.x + static_cast<int>(std::lround((tx(x) - xlo) / (xhi - xlo) * area.width)); };
  auto py = [&](double y) { return area.y + area.height - static_cast<int>(std::lround((y - ylo) / (yhi - ylo) * area.height)); };

  for (double t : ticks(ylo, yhi)) {
    int y = py(t);
    cv::line(img, {area.x, y}, {area.x + area.width, y}, {230, 230, 230}, 1);
    text(img, format_tick(t), {area.x - 6, y + 4}, 0.4, 2);
  }
  for (double t : ticks(xlo, xhi)) {
    int x = area.x + static_cast<int>(std::lround((t - xlo) / (xhi - xlo) * area.width));
    cv::line(img, {x, area.y}, {x, area.y + area.height}, {230, 230, 230}, 1);
    text(img, chart.log_x ? format_tick(std::pow(10.0, t)) : format_tick(t), {x, area.y + area.height + 16}, 0.4, 1);
  }
  cv::rectangle(img, area, {0, 0, 0}, 1);
  for (double m : chart.vertical_markers) {
    int x = px(m);
    for (int y = area.y; y < area.y + area.height; y += 8) cv::line(img, {x, y}, {x, std::min(y + 4, area.y + area.height)}, {90, 90, 90}, 1);
  }
  int legend_y = area.y + 16;
  for (size_t k = 0; k < chart.series.size(); ++k) {
    const auto& s = chart.series[k];
    cv::Scalar c = (s.colour == cv::Scalar(0, 0, 0)) ? kPalette[k % 8] : s.colour;
    cv::Point prev(-1, -1);
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        prev = {-1, -1};
        continue;
      }
      cv::Point p(px(s.x[i]), py(s.y[i]));
      if (s.line && prev.x >= 0) cv::line(img, prev, p, c, 2, cv::LINE_AA);
      if (s.markers) cv::circle(img, p, 3, c, cv::FILLED, cv::LINE_AA);
      prev = p;
    }
    if (!s.label.empty()) {
      int lx = area.x + area.width - 170;
      cv::line(img, {lx, legend_y - 4}, {lx + 20, legend_y - 4}, c, 2);
      text(img, s.label, {lx + 26, legend_y}, 0.4);
      legend_y += 16;
    }
  }
  text(img, chart.title, {chart.width / 2, 22}, 0.55, 1);
  text(img, chart.x_label, {area.x + area.width / 2, chart.height - 14}, 0.45, 1);
  text(img, chart.y_label, {16, area.y + area.height / 2}, 0.45, 0, true);
  return img;
}

Result<cv::Mat> render_heat_map(const HeatMap& map) {
  const size_t cols = map.x.size(), rows = map.y.size();
  if (cols < 2 || rows < 2) return InvalidArgument("heat map needs at least 2 x 2 cells");
  if (map.value.size() != cols * rows) return InvalidArgument("heat map: value count is not rows * cols");
  if (!(map.vmax > map.vmin)) return InvalidArgument("heat map: vmax must exceed vmin");
  cv::Mat grey(static_cast<int>(rows), static_cast<int>(cols), CV_8UC1);
  for (size_t r = 0; r < rows; ++r)
    for (size_t c = 0; c < cols; ++c) {
      double t = (map.value[r * cols + c] - map.vmin) / (map.vmax - map.vmin);
      grey.at<uint8_t>(static_cast<int>(r), static_cast<int>(c)) = cv::saturate_cast<uint8_t>(std::clamp(t, 0.0, 1.0) * 255.0);
    }
  cv::Mat colour;
  cv::applyColorMap(grey, colour, cv::COLORMAP_VIRIDIS);
  cv::Mat big;
  cv::resize(colour, big, {static_cast<int>(cols) * map.cell_px, static_cast<int>(rows) * map.cell_px}, 0, 0, cv::INTER_NEAREST);

  const int left = 70, top = 35, bottom = 55, bar_w = 18, right = 110;
  cv::Mat img(big.rows + top + bottom, big.cols + left + right, CV_8UC3, cv::Scalar(255, 255, 255));
  big.copyTo(img(cv::Rect(left, top, big.cols, big.rows)));
  cv::rectangle(img, cv::Rect(left, top, big.cols, big.rows), {0, 0, 0}, 1);
  auto col_px = [&](double x) { return left + static_cast<int>(std::lround((x - map.x.front()) / (map.x.back() - map.x.front()) * (big.cols - 1))); };
  auto row_px = [&](double y) { return top + static_cast<int>(std::lround((map.y.front() - y) / (map.y.front() - map.y.back()) * (big.rows - 1))); };
  for (double t : ticks(std::min(map.x.front(), map.x.back()), std::max(map.x.front(), map.x.back()))) {
    int x = col_px(t);
    cv::line(img, {x, top + big.rows}, {x, top + big.rows + 4}, {0, 0, 0}, 1);
    text(img, format_tick(t), {x, top + big.rows + 18}, 0.4, 1);
  }
  for (double t : ticks(std::min(map.y.front(), map.y.back()), std::max(map.y.front(), map.y.back()))) {
    int y = row_px(t);
    cv::line(img, {left - 4, y}, {left, y}, {0, 0, 0}, 1);
    text(img, format_tick(t), {left - 7, y + 4}, 0.4, 2);
  }
  // Colour scale.
  const int bx = left + big.cols + 20;
  for (int y = 0; y < big.rows; ++y) {
    cv::Mat one(1, 1, CV_8UC1, cv::Scalar(255 - y * 255 / std::max(1, big.rows - 1)));
    cv::Mat c;
    cv::applyColorMap(one, c, cv::COLORMAP_VIRIDIS);
    cv::line(img, {bx, top + y}, {bx + bar_w, top + y}, cv::Scalar(c.at<cv::Vec3b>(0, 0)), 1);
  }
  cv::rectangle(img, cv::Rect(bx, top, bar_w, big.rows), {0, 0, 0}, 1);
  for (double t : ticks(map.vmin, map.vmax, 5)) {
    int y = top + static_cast<int>(std::lround((map.vmax - t) / (map.vmax - map.vmin) * (big.rows - 1)));
    text(img, format_tick(t), {bx + bar_w + 4, y + 4}, 0.4);
  }
  text(img, map.value_label, {bx + bar_w / 2, top - 8}, 0.4, 1);
  text(img, map.title, {img.cols / 2, 22}, 0.55, 1);
  text(img, map.x_label, {left + big.cols / 2, img.rows - 12}, 0.45, 1);
  text(img, map.y_label, {16, top + big.rows / 2}, 0.45, 0, true);
  return img;
}

Status write_png(const std::string& path, const cv::Mat& image) {
  std::vector<uint8_t> bytes;
  try {
    if (!cv::imencode(".png", image, bytes)) return IoError("cannot encode PNG for '" + path + "'");
  } catch (const cv::Exception& e) {
    return IoError("cannot encode PNG for '" + path + "': " + e.what());
  }
  return write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace fro::plot
