// Under Xvfb (tests/display/CMakeLists.txt: xvfb-run -a -s "-screen 0 1400x350x24"): two x11
// panels side by side on one wide screen show known layer images through a known alignment; a
// screenshot (xwd, then /usr/bin/convert) must equal, pixel for pixel, what the alignment predicts.
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <random>

#include <gtest/gtest.h>

#include "display/output_pipeline.h"
#include "display/panel_group.h"
#include "display/patterns.h"
#include "display/x11/x11_panel.h"

namespace fro::display {
namespace {

const cv::Size kPanel(700, 350);

std::string why_no_x() {
  const char* d = std::getenv("DISPLAY");
  if (d == nullptr || *d == '\0') return "DISPLAY is unset: run this suite under xvfb-run (ctest -R display_x11 does)";
  if (access("/usr/bin/xwd", X_OK) != 0) return "/usr/bin/xwd is missing (x11-apps)";
  if (access("/usr/bin/convert", X_OK) != 0) return "/usr/bin/convert is missing (imagemagick)";
  return "";
}

// Smooth content plus sharp features in each channel, so a wrong offset or scale shows.
cv::Mat layer_image(int seed) {
  cv::Mat img(kPanel, CV_32FC3);
  for (int y = 0; y < kPanel.height; ++y)
    for (int x = 0; x < kPanel.width; ++x)
      img.at<cv::Vec3f>(y, x) = cv::Vec3f(static_cast<float>(0.5 + 0.4 * std::sin(0.031 * x + 0.017 * y + seed)),
                                          static_cast<float>(0.5 + 0.4 * std::cos(0.023 * x - 0.041 * y + seed)),
                                          static_cast<float>((x * 7 + y * 3 + seed) % 97 / 96.0));
  CrossPattern c;
  c.size = kPanel;
  c.centre = {200.3 + seed, 120.6};
  cv::Mat cross = *render_cross(c);
  img = cv::max(img, cross);
  return img;
}

// Bilinear sample with zero outside, in double.
double sample(const cv::Mat& img, int plane, cv::Point2d s) {
  const int x0 = static_cast<int>(std::floor(s.x)), y0 = static_cast<int>(std::floor(s.y));
  const double fx = s.x - x0, fy = s.y - y0;
  auto at = [&](int x, int y) -> double {
    if (x < 0 || y < 0 || x >= img.cols || y >= img.rows) return 0.0;
    return img.at<cv::Vec3f>(y, x)[plane];
  };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) + fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
}

struct Comparison {
  int exact = 0, ambiguous = 0, wrong = 0;
  std::string first_wrong;
};

// Compares a screenshot region with the prediction computed independently of the pipeline: the
// alignment's source point in double precision, bilinear, the flip, then encode_8bit. A code may
// differ only where the prediction lies within 1e-5 (linear) of the rounding threshold between
// the two codes, where float and double arithmetic can fairly disagree.
Comparison compare(const cv::Mat& shot, const cv::Mat& layer, const PanelOutputConfig& panel) {
  Comparison c;
  for (int y = 0; y < kPanel.height; ++y)
    for (int x = 0; x < kPanel.width; ++x)
      for (Channel ch : kChannels) {
        const int plane = bgr_index(ch);
        const int vx = panel.mirror_x ? kPanel.width - 1 - x : x, vy = panel.mirror_y ? kPanel.height - 1 - y : y;
        const double p = sample(layer, plane, source_point(panel.alignment[ch], kPanel, {double(vx), double(vy)}));
        const int want = encode_8bit(static_cast<float>(p), TransferFunction::kSrgb);
        const int got = shot.at<cv::Vec3b>(y, x)[plane];
        if (got == want) {
          ++c.exact;
          continue;
        }
        const int upper = std::max(got, want);
        const double threshold = decode((upper - 0.5) / 255.0, TransferFunction::kSrgb);
        if (std::abs(got - want) == 1 && std::abs(p - threshold) < 1e-5) {
          ++c.ambiguous;
        } else if (c.wrong++ == 0) {
          c.first_wrong = "pixel (" + std::to_string(x) + ", " + std::to_string(y) + ") channel " + channel_name(ch) + ": got " +
                          std::to_string(got) + ", predicted " + std::to_string(want) + " (linear " + std::to_string(p) + ")";
        }
      }
  return c;
}

TEST(X11Panels, ScreenshotEqualsWhatTheAlignmentPredicts) {
  if (const std::string why = why_no_x(); !why.empty()) GTEST_SKIP() << why;
  PanelRegistry registry;
  add_hardware_backends(registry);
  Result<PanelGroup> group = PanelGroup::open(registry, {"x11:@0,0,700x350", "x11:@700,0,700x350"}, {.frame_rate_hz = 0});
  ASSERT_TRUE(group.ok()) << group.status().to_string();

  OutputPipelineOptions o;
  PanelOutputConfig front{kPanel, false, false, {}}, back{kPanel, true, false, {}};
  front.alignment[Channel::kR] = {{1.002, 1.001}, {0.4, -0.25}};
  front.alignment[Channel::kB] = {{0.998, 0.999}, {-0.6, 0.3}};
  back.alignment[Channel::kR] = {{1.001, 1.001}, {0.3, 0.3}};
  back.alignment[Channel::kG] = {{0.9995, 1.0}, {1.5, -2.0}};
  back.alignment[Channel::kB] = {{1.003, 0.997}, {-0.2, 0.7}};
  o.panels = {front, back};
  Result<OutputPipeline> pipeline = OutputPipeline::create(o);
  ASSERT_TRUE(pipeline.ok());
  const std::vector<cv::Mat> layers = {layer_image(0), layer_image(11)};
  std::vector<cv::Mat> encoded;
  ASSERT_TRUE(pipeline->process_frame(layers, 0, encoded).ok());
  // Two presents: the first maps freshly created windows; the second is what a stream looks like.
  ASSERT_TRUE(group->present(encoded).ok());
  Result<PresentInfo> info = group->present(encoded);
  ASSERT_TRUE(info.ok()) << info.status().to_string();
  EXPECT_EQ(info->frame_index, 1u);

  Result<cv::Mat> shot = x11::capture_screen(std::getenv("DISPLAY"));
  ASSERT_TRUE(shot.ok()) << shot.status().to_string();
  ASSERT_EQ(shot->size(), cv::Size(1400, 350)) << "the suite's X screen is 1400x350";
  for (size_t i = 0; i < 2; ++i) {
    const cv::Mat region = (*shot)(cv::Rect(static_cast<int>(i) * 700, 0, 700, 350));
    // The display path itself is lossless: the screen holds the encoded frame bit for bit.
    EXPECT_EQ(cv::norm(region, encoded[i], cv::NORM_INF), 0.0) << "panel " << i;
    const Comparison c = compare(region, layers[i], o.panels[i]);
    EXPECT_EQ(c.wrong, 0) << "panel " << i << ": " << c.first_wrong;
    EXPECT_LT(c.ambiguous, 100) << "panel " << i;
    EXPECT_GT(c.exact, 700 * 350 * 3 - 100);
  }
}

TEST(X11Panels, ADifferentFrameReplacesTheLast) {
  if (const std::string why = why_no_x(); !why.empty()) GTEST_SKIP() << why;
  PanelRegistry registry;
  add_hardware_backends(registry);
  Result<PanelGroup> group = PanelGroup::open(registry, {"x11:@0,0,700x350", "x11:@700,0,700x350"}, {});
  ASSERT_TRUE(group.ok()) << group.status().to_string();
  std::mt19937 rng(3);
  for (int k = 0; k < 3; ++k) {
    std::vector<cv::Mat> frames(2);
    for (auto& f : frames) {
      f.create(kPanel, CV_8UC3);
      cv::randu(f, 0, 256);
    }
    ASSERT_TRUE(group->present(frames).ok());
    Result<cv::Mat> shot = x11::capture_screen(std::getenv("DISPLAY"));
    ASSERT_TRUE(shot.ok()) << shot.status().to_string();
    EXPECT_EQ(cv::norm((*shot)(cv::Rect(0, 0, 700, 350)), frames[0], cv::NORM_INF), 0.0) << "frame " << k;
    EXPECT_EQ(cv::norm((*shot)(cv::Rect(700, 0, 700, 350)), frames[1], cv::NORM_INF), 0.0) << "frame " << k;
  }
  EXPECT_EQ(group->stats().frames, 3u);
}

TEST(X11Panels, ARectangleOffTheScreenOrASecondDisplayIsRefused) {
  if (const std::string why = why_no_x(); !why.empty()) GTEST_SKIP() << why;
  PanelRegistry registry;
  add_hardware_backends(registry);
  Result<std::unique_ptr<Panel>> off = registry.open("x11:@1000,0,700x350");
  ASSERT_FALSE(off.ok());
  EXPECT_EQ(off.status().code(), ErrorCode::kOutOfRange);
  EXPECT_NE(off.status().message().find("1400x350"), std::string::npos) << off.status().message();
  Result<std::unique_ptr<Panel>> p = registry.open("x11:@0,0,64x32");
  ASSERT_TRUE(p.ok()) << p.status().to_string();
  EXPECT_EQ((*p)->show(cv::Mat(10, 10, CV_8UC3)).code(), ErrorCode::kInvalidArgument);
  Result<std::unique_ptr<Panel>> other = registry.open("x11::918@0,0,64x32");
  EXPECT_FALSE(other.ok());
}

}  // namespace
}  // namespace fro::display
