// Small rigs for fast tests: the paper's 700 x 350 layers over 38 x 19 deg, and a 256 x 144 sensor of
// 2.56 x 1.44 mm behind the 12 mm lens (12.2 x 6.9 deg; a camera pixel is 0.9 layer pixel, close to
// the real camera's sampling, so blur and focus behave as on the full sensor).
#pragma once

#include <memory>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "sim/rig.h"

namespace fro::sim::testing {

inline SimOptions small_options(bool imperfections = false, bool noise = false, uint64_t seed = 7) {
  SimOptions o;
  o.seed = seed;
  o.imperfections = imperfections;
  o.noise = noise;
  o.sensor_width_px = 256;
  o.sensor_height_px = 144;
  o.sensor_width_mm = 2.56;
  o.sensor_height_mm = 1.44;
  o.blur_oversampling = 1;  // faster; the renderer test sets the default 2
  return o;
}

inline std::shared_ptr<SimRig> make_rig(const SimOptions& o) {
  auto rig = SimRig::create(o);
  EXPECT_TRUE(rig.ok()) << rig.status().to_string();
  return rig.ok() ? *rig : nullptr;
}

// Shows `bgr8` on layer `layer` (and black on the others).
inline void show(SimRig& rig, int layer, const cv::Mat& bgr8) {
  const int n = static_cast<int>(rig.options().layers.layers.size());
  for (int j = 0; j < n; ++j) {
    auto panel = rig.panel(j);
    ASSERT_TRUE(panel.ok());
    const cv::Mat img = j == layer ? bgr8 : cv::Mat::zeros((*panel)->size(), CV_8UC3);
    ASSERT_TRUE((*panel)->show(img).ok());
    ASSERT_TRUE((*panel)->commit().ok());
  }
}

// Intensity-weighted centroid of a single-channel image (after subtracting `floor`).
inline cv::Point2d centroid(const cv::Mat& img, double floor = 0.0) {
  cv::Mat f;
  img.convertTo(f, CV_64F);
  double sw = 0, sx = 0, sy = 0;
  for (int y = 0; y < f.rows; ++y)
    for (int x = 0; x < f.cols; ++x) {
      const double w = std::max(0.0, f.at<double>(y, x) - floor);
      sw += w, sx += w * x, sy += w * y;
    }
  return sw > 0 ? cv::Point2d(sx / sw, sy / sw) : cv::Point2d(-1, -1);
}

}  // namespace fro::sim::testing
