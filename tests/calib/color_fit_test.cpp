// The joint colour fit on synthetic dot observations: recovery of every channel's magnification and
// shift with a believable standard deviation, and robustness to a displaced (spurious) dot.
#include <random>

#include <gtest/gtest.h>

#include "calib/color_fit.h"

namespace fro::calib {
namespace {

struct Synthetic {
  std::vector<DotObservation> obs;
  double m[2][3][2], t[2][3][2];
};

Synthetic synthesize(double noise, uint32_t seed) {
  Synthetic s;
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0, noise);
  std::uniform_real_distribution<double> u(-1, 1);
  const cv::Size size(700, 350);
  const cv::Point2d k(349.5, 174.5);
  for (int j = 0; j < 2; ++j)
    for (int c = 0; c < 3; ++c)
      for (int a = 0; a < 2; ++a) {
        s.m[j][c][a] = c == 1 ? 1.0 : 1.0 + 0.004 * u(rng);
        s.t[j][c][a] = c == 1 ? 0.0 : 0.8 * u(rng);
      }
  const double rot[2] = {0.002, -0.001};
  int dot = 0;
  for (int r = 0; r < 7; ++r)
    for (int cix = 0; cix < 13; ++cix, ++dot) {
      const cv::Point2d p(80 + 45.0 * cix, 40 + 45.0 * r);
      for (int j = 0; j < 2; ++j)
        for (int c = 0; c < 3; ++c) {
          cv::Point2d y(k.x + s.m[j][c][0] * (p.x - k.x) + s.t[j][c][0], k.y + s.m[j][c][1] * (p.y - k.y) + s.t[j][c][1]);
          // The layer's registration (a small rotation and shift), then a mild homography to the sensor.
          const cv::Point2d d = y - k;
          y = k + cv::Point2d(d.x - rot[j] * d.y + 0.3 * j, rot[j] * d.x + d.y - 0.2 * j);
          const double w = 1 + 1e-5 * (y.x - k.x);
          const cv::Point2d q((2.33 * (y.x - k.x) + 640) / w + n(rng), (2.33 * (y.y - k.y) + 360) / w + n(rng));
          s.obs.push_back({j, c, dot, p, q});
        }
    }
  return s;
}

TEST(ColorFit, RecoversEveryChannelWithItsStdDev) {
  Synthetic s = synthesize(0.03, 1);
  auto rep = fit_color(s.obs, {{700, 350}, {700, 350}}, {});
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_NEAR(rep->camera_px_per_panel_px, 2.33, 0.01);
  for (int j = 0; j < 2; ++j)
    for (int c : {0, 2})
      for (int a = 0; a < 2; ++a) {
        const ChannelAlignment& al = rep->layers[static_cast<size_t>(j)].channels[static_cast<size_t>(c)];
        EXPECT_GT(al.magnification_std[static_cast<size_t>(a)], 0.0);
        EXPECT_NEAR(al.magnification[static_cast<size_t>(a)], s.m[j][c][a], 5 * al.magnification_std[static_cast<size_t>(a)] + 1e-7);
        EXPECT_NEAR(al.shift_px[static_cast<size_t>(a)], s.t[j][c][a], 5 * al.shift_std_px[static_cast<size_t>(a)] + 1e-6);
        EXPECT_LT(std::abs(al.magnification[static_cast<size_t>(a)] - s.m[j][c][a]), 2e-4);
        EXPECT_LT(std::abs(al.shift_px[static_cast<size_t>(a)] - s.t[j][c][a]), 0.05);
        EXPECT_NEAR(al.scale[static_cast<size_t>(a)], 1.0 / al.magnification[static_cast<size_t>(a)], 1e-12);
      }
  EXPECT_GT(rep->residual_rms_before_px, 0.3);
  EXPECT_LT(rep->residual_rms_after_px, 0.03);
  EXPECT_EQ(rep->outliers, 0);
}

TEST(ColorFit, ADisplacedDotDoesNotSpoilIt) {
  Synthetic s = synthesize(0.03, 2);
  auto clean = fit_color(s.obs, {{700, 350}, {700, 350}}, {});
  ASSERT_TRUE(clean.ok());
  // A spurious detection matched in place of dot 20 of layer 1 red, 4 camera px off, and a dot missing.
  for (auto& o : s.obs)
    if (o.layer == 1 && o.channel == 0 && o.dot == 20) o.camera += cv::Point2d(4, -3);
  s.obs.erase(s.obs.begin() + 5);
  auto rep = fit_color(s.obs, {{700, 350}, {700, 350}}, {});
  ASSERT_TRUE(rep.ok()) << rep.status().to_string();
  EXPECT_EQ(rep->outliers, 1);
  for (int a = 0; a < 2; ++a) {
    EXPECT_NEAR(rep->layers[1].channels[0].magnification[static_cast<size_t>(a)],
                clean->layers[1].channels[0].magnification[static_cast<size_t>(a)], 3e-5);
    EXPECT_NEAR(rep->layers[1].channels[0].shift_px[static_cast<size_t>(a)], clean->layers[1].channels[0].shift_px[static_cast<size_t>(a)], 0.01);
  }
}

TEST(ColorFit, RefusesAChannelWithTooFewDots) {
  Synthetic s = synthesize(0.03, 3);
  std::vector<DotObservation> few;
  for (const auto& o : s.obs)
    if (!(o.layer == 1 && o.channel == 2 && o.dot > 3)) few.push_back(o);
  auto rep = fit_color(few, {{700, 350}, {700, 350}}, {});
  ASSERT_FALSE(rep.ok());
  EXPECT_NE(rep.status().message().find("layer 1 channel b"), std::string::npos) << rep.status().message();
}

}  // namespace
}  // namespace fro::calib
