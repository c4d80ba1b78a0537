#include "display/patterns.h"

#include <cmath>

#include <gtest/gtest.h>

namespace fro::display {
namespace {

// Intensity-weighted centre of plane `p` over a window.
cv::Point2d centroid(const cv::Mat& img, int p, cv::Rect window) {
  double sw = 0, sx = 0, sy = 0;
  for (int y = window.y; y < window.y + window.height; ++y)
    for (int x = window.x; x < window.x + window.width; ++x) {
      const double v = img.at<cv::Vec3f>(y, x)[p];
      sw += v;
      sx += v * x;
      sy += v * y;
    }
  return {sx / sw, sy / sw};
}

TEST(Cross, CentreSitsAtTheRequestedSubPixelPosition) {
  for (cv::Point2d c : {cv::Point2d(123.37, 45.81), cv::Point2d(350.0, 175.5), cv::Point2d(600.91, 300.09)}) {
    CrossPattern p;
    p.centre = c;
    Result<cv::Mat> img = render_cross(p);
    ASSERT_TRUE(img.ok()) << img.status().to_string();
    const cv::Rect all(0, 0, 700, 350);
    const cv::Point2d m = centroid(*img, 1, all);
    EXPECT_NEAR(m.x, c.x, 1e-4);
    EXPECT_NEAR(m.y, c.y, 1e-4);
    // Each arm alone, away from the centre, has the centre's coordinate across it.
    const int cy = static_cast<int>(std::lround(c.y)), cx = static_cast<int>(std::lround(c.x));
    const cv::Point2d vertical_arm = centroid(*img, 1, cv::Rect(cx - 5, cy + 6, 11, 10));
    const cv::Point2d horizontal_arm = centroid(*img, 1, cv::Rect(cx + 6, cy - 5, 10, 11));
    EXPECT_NEAR(vertical_arm.x, c.x, 1e-4);
    EXPECT_NEAR(horizontal_arm.y, c.y, 1e-4);
    // Total light = area of the union of the bars.
    const double w = p.line_width_px, L = p.arm_length_px;
    EXPECT_NEAR(cv::sum(*img)[1], 2 * (2 * L * w) - w * w, 1e-3);
  }
}

TEST(Cross, OneChannelOnlyWhenAsked) {
  CrossPattern p;
  p.colour.channel = Channel::kR;
  p.colour.level = 0.5f;
  const cv::Mat img = *render_cross(p);
  const cv::Scalar s = cv::sum(img);
  EXPECT_GT(s[bgr_index(Channel::kR)], 0);
  EXPECT_EQ(s[bgr_index(Channel::kG)], 0);
  EXPECT_EQ(s[bgr_index(Channel::kB)], 0);
  double hi;
  cv::minMaxLoc(img.reshape(1), nullptr, &hi);
  EXPECT_FLOAT_EQ(static_cast<float>(hi), 0.5f);
}

TEST(Cross, ClippedAtTheEdgeWithoutFault) {
  CrossPattern p;
  p.centre = {-3.2, 2.1};
  ASSERT_TRUE(render_cross(p).ok());
  p.centre = {5000, 5000};
  Result<cv::Mat> far = render_cross(p);
  ASSERT_TRUE(far.ok());
  EXPECT_EQ(cv::sum(*far)[0], 0);
}

TEST(Dots, CentroidsAreTheListedCentresInTheirChannel) {
  DotGridPattern p;
  p.centre = cv::Point2d(351.3, 170.77);
  p.colour.channel = Channel::kB;
  Result<cv::Mat> img = render_dot_grid(p);
  ASSERT_TRUE(img.ok());
  const std::vector<cv::Point2d> centres = dot_centres(p);
  ASSERT_EQ(centres.size(), 45u);
  EXPECT_LT(centres[0].x, centres[1].x);  // row-major, left to right
  EXPECT_LT(centres[0].y, centres[9].y);
  for (const cv::Point2d& c : centres) {
    const cv::Rect win(static_cast<int>(c.x) - 12, static_cast<int>(c.y) - 12, 25, 25);
    const cv::Point2d m = centroid(*img, bgr_index(Channel::kB), win);
    EXPECT_NEAR(m.x, c.x, 1e-4);
    EXPECT_NEAR(m.y, c.y, 1e-4);
  }
  EXPECT_EQ(cv::sum(*img)[bgr_index(Channel::kR)], 0);
  EXPECT_EQ(cv::sum(*img)[bgr_index(Channel::kG)], 0);
}

TEST(Grating, FollowsItsFormulaAndHasItsPeriod) {
  GratingPattern p;
  p.period_px = 20;
  p.angle_deg = 0;
  p.phase_rad = 0.3;
  const cv::Mat img = *render_grating(p);
  for (int x = 0; x < 700; x += 13) {
    const double want = 0.5 + 0.5 * std::cos(2 * CV_PI * (x - 349.5) / 20 + 0.3);
    EXPECT_NEAR(img.at<cv::Vec3f>(10, x)[0], want, 1e-6);
    EXPECT_EQ(img.at<cv::Vec3f>(10, x), img.at<cv::Vec3f>(300, x)) << "vertical bars at 0 degrees";
  }
  // Whole periods average to the mean.
  EXPECT_NEAR(cv::mean(img(cv::Rect(0, 0, 700, 350)))[0], 0.5, 1e-6);
  p.angle_deg = 90;
  p.channel = Channel::kG;
  const cv::Mat horiz = *render_grating(p);
  EXPECT_EQ(horiz.at<cv::Vec3f>(10, 0), horiz.at<cv::Vec3f>(10, 600));
  EXPECT_EQ(cv::sum(horiz)[bgr_index(Channel::kR)], 0);
}

TEST(Patterns, BadParametersAreRefusedAndNamed) {
  CrossPattern c;
  c.line_width_px = 0;
  EXPECT_NE(render_cross(c).status().message().find("line_width_px"), std::string::npos);
  c = {};
  c.centre.x = std::nan("");
  EXPECT_NE(render_cross(c).status().message().find("centre"), std::string::npos);
  c = {};
  c.colour.level = 1.5f;
  EXPECT_NE(render_cross(c).status().message().find("level"), std::string::npos);
  DotGridPattern d;
  d.sigma_px = 0.1;
  EXPECT_NE(render_dot_grid(d).status().message().find("sigma_px"), std::string::npos);
  d = {};
  d.count = {0, 3};
  EXPECT_FALSE(render_dot_grid(d).ok());
  GratingPattern g;
  g.period_px = 1.5;
  EXPECT_NE(render_grating(g).status().message().find("Nyquist"), std::string::npos);
  g = {};
  g.mean = 0.8f;
  EXPECT_FALSE(render_grating(g).ok());
  g = {};
  g.size = {0, 100};
  EXPECT_NE(render_grating(g).status().message().find("size"), std::string::npos);
}

}  // namespace
}  // namespace fro::display
