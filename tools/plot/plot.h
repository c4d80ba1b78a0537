// Small PNG plots drawn with OpenCV (no plotting dependency on Debian 12 that C++ can call):
// line/scatter charts with labelled axes and a legend, and heat maps with a colour scale.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::plot {

struct Series {
  std::string label;
  std::vector<double> x, y;
  cv::Scalar colour{0, 0, 0};  // BGR; black picks from the palette
  bool markers = false;        // draw points as well as lines
  bool line = true;
};

struct Chart {
  std::string title, x_label, y_label;
  std::vector<Series> series;
  std::vector<double> vertical_markers;  // dashed vertical lines (e.g. the target depth)
  int width = 800, height = 500;
  bool log_x = false;
};

// Renders the chart into a BGR 8-bit image.
Result<cv::Mat> render_chart(const Chart& chart);

struct HeatMap {
  std::string title, x_label, y_label, value_label;
  std::vector<double> x;      // column coordinates, ascending
  std::vector<double> y;      // row coordinates, row 0 at the top
  std::vector<double> value;  // rows * cols
  double vmin = 0, vmax = 1;
  int cell_px = 4;
};

Result<cv::Mat> render_heat_map(const HeatMap& map);

// Writes a PNG (atomically: a reader never sees half a file).
Status write_png(const std::string& path, const cv::Mat& image);

}  // namespace fro::plot
