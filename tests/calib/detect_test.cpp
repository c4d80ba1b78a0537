// Detection on images rendered here (a test helper, not calib code): sub-pixel crosses and dots at
// random phases, with blur and noise, and grid matching with missing and spurious dots.
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "calib/detect.h"

namespace fro::calib {
namespace {

// A cross with Gaussian bars (sigma s) at a sub-pixel centre, on a background, with noise.
cv::Mat cross_image(cv::Size size, cv::Point2d c, double arm, double s, double noise, uint32_t seed) {
  cv::Mat img(size, CV_32F, cv::Scalar(0.05));
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) {
      const double dx = x - c.x, dy = y - c.y;
      double v = 0;
      if (std::abs(dy) <= arm) v = std::max(v, std::exp(-dx * dx / (2 * s * s)));
      if (std::abs(dx) <= arm) v = std::max(v, std::exp(-dy * dy / (2 * s * s)));
      img.at<float>(y, x) += static_cast<float>(0.6 * v);
    }
  cv::Mat n(size, CV_32F);
  cv::RNG rng(seed);
  rng.fill(n, cv::RNG::NORMAL, 0, noise);
  return img + n;
}

TEST(Detect, WindowedCentroidIsUnbiasedAtAnyPhase) {
  for (double c : {10.0, 10.25, 10.5, 10.77}) {
    std::vector<double> p(21);
    for (int i = 0; i < 21; ++i) p[static_cast<size_t>(i)] = std::exp(-(i - c) * (i - c) / 4.5);
    EXPECT_NEAR(windowed_centroid_1d(p, 9.0, 5.0), c, 2e-3) << c;
  }
}

TEST(Detect, CrossToAHundredthOfAPixel) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> phase(0, 1);
  for (int i = 0; i < 6; ++i) {
    const cv::Point2d truth(120 + phase(rng), 90 + phase(rng));
    cv::Mat img = cross_image({256, 192}, truth, 50, 2.2, 0.01, static_cast<uint32_t>(i));
    CrossDetectOptions o;
    o.arm_length_px = 50;
    o.line_width_px = 6;
    auto d = detect_cross(img, o);
    ASSERT_TRUE(d.ok()) << d.status().to_string();
    EXPECT_NEAR(d->centre.x, truth.x, 0.02);
    EXPECT_NEAR(d->centre.y, truth.y, 0.02);
  }
}

TEST(Detect, NoCrossIsNotFoundNotAGuess) {
  cv::Mat img(192, 256, CV_32F);
  cv::RNG(3).fill(img, cv::RNG::NORMAL, 0.1, 0.01);
  CrossDetectOptions o;
  EXPECT_EQ(detect_cross(img, o).status().code(), ErrorCode::kNotFound);
  // Cut by the border.
  cv::Mat edge = cross_image({256, 192}, {10, 90}, 50, 2, 0.001, 1);
  EXPECT_EQ(detect_cross(edge, o).status().code(), ErrorCode::kNotFound);
  EXPECT_EQ(detect_cross(cv::Mat(), o).status().code(), ErrorCode::kInvalidArgument);
}

TEST(Detect, DotsAndGridMatchingWithMissingAndSpuriousDots) {
  cv::Mat img(300, 400, CV_32F, cv::Scalar(0.02));
  std::vector<cv::Point2d> grid, truth;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> jitter(-0.5, 0.5);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 6; ++c) {
      grid.push_back({50.0 + 60 * c, 50.0 + 65 * r});
      truth.push_back(grid.back() + cv::Point2d(7.3 + jitter(rng), -4.1 + jitter(rng)));  // a shift the matcher must find
    }
  auto draw = [&](cv::Point2d c) {
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x)
        img.at<float>(y, x) += static_cast<float>(0.5 * std::exp(-((x - c.x) * (x - c.x) + (y - c.y) * (y - c.y)) / (2 * 16.0)));
  };
  for (size_t k = 0; k < truth.size(); ++k)
    if (k != 7) draw(truth[k]);  // dot 7 is missing
  draw({140, 120});                // a spurious one, between grid dots
  cv::Mat n(img.size(), CV_32F);
  cv::RNG(9).fill(n, cv::RNG::NORMAL, 0, 0.005);
  img += n;
  DotDetectOptions o;
  o.sigma_px = 4;
  auto dots = detect_dots(img, o);
  ASSERT_TRUE(dots.ok());
  EXPECT_EQ(dots->size(), truth.size());  // 23 real + 1 spurious
  GridMatch m = match_grid(*dots, grid, 60);
  EXPECT_EQ(m.matched, 23);
  EXPECT_EQ(m.unmatched_detections, 1);
  EXPECT_FALSE(m.observed[7].has_value());
  for (size_t k = 0; k < truth.size(); ++k) {
    if (!m.observed[k]) continue;
    EXPECT_NEAR(m.observed[k]->x, truth[k].x, 0.05);
    EXPECT_NEAR(m.observed[k]->y, truth[k].y, 0.05);
  }
}

}  // namespace
}  // namespace fro::calib
