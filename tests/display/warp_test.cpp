// The alignment warp against analytic expectations: bilinear resampling reproduces any function
// that is linear in x and in y exactly, so a ramp gives a closed-form answer at every pixel.
#include <cmath>

#include <gtest/gtest.h>

#include "display/output_pipeline.h"

namespace fro::display {
namespace {

const cv::Size kSize(700, 350);

// A bilinear function of position, different per BGR plane, kept within [0, 1] on the image.
double ramp(int plane, double x, double y) {
  const double a[3] = {0.1, 0.2, 0.05}, bx[3] = {0.001, 0.0007, -0.0004}, by[3] = {0.0009, -0.0012, 0.0015},
               bxy[3] = {1e-6, 2e-6, -1e-6};
  const double x0 = plane == 2 ? 699 - x : x;
  return a[plane] + bx[plane] * x0 + by[plane] * y + bxy[plane] * x0 * y + (plane == 1 ? 0.42 : plane == 2 ? 0.3 : 0.0);
}

cv::Mat ramp_image() {
  cv::Mat img(kSize, CV_32FC3);
  for (int y = 0; y < kSize.height; ++y)
    for (int x = 0; x < kSize.width; ++x)
      for (int p = 0; p < 3; ++p) img.at<cv::Vec3f>(y, x)[p] = static_cast<float>(ramp(p, x, y));
  return img;
}

// The expected value of plane p at output pixel (x, y): the ramp at the source point, with the
// zero padding outside the image applied per axis as bilinear weights.
double expected(const ChannelAlignment& a, int plane, int x, int y) {
  const cv::Point2d s = source_point(a, kSize, {static_cast<double>(x), static_cast<double>(y)});
  auto axis_weight_inside = [](double src, int n, double* lo_w, double* hi_w, int* lo) {
    *lo = static_cast<int>(std::floor(src));
    const double f = src - *lo;
    *lo_w = (*lo >= 0 && *lo < n) ? 1 - f : 0;
    *hi_w = (*lo + 1 >= 0 && *lo + 1 < n) ? f : 0;
  };
  double wx0, wx1, wy0, wy1;
  int x0, y0;
  axis_weight_inside(s.x, kSize.width, &wx0, &wx1, &x0);
  axis_weight_inside(s.y, kSize.height, &wy0, &wy1, &y0);
  return wy0 * (wx0 * ramp(plane, x0, y0) + wx1 * ramp(plane, x0 + 1, y0)) +
         wy1 * (wx0 * ramp(plane, x0, y0 + 1) + wx1 * ramp(plane, x0 + 1, y0 + 1));
}

OutputPipeline make(const LayerAlignment& a, bool mirror_x = false, bool mirror_y = false) {
  OutputPipelineOptions o;
  o.panels.push_back({kSize, mirror_x, mirror_y, a});
  Result<OutputPipeline> p = OutputPipeline::create(o);
  EXPECT_TRUE(p.ok()) << p.status().to_string();
  return std::move(p).value();
}

TEST(Warp, ScaleOnePointZeroZeroOneOffsetPointThreeMatchesTheAnalyticRamp) {
  LayerAlignment a;
  for (Channel c : kChannels) a[c] = {{1.001, 1.001}, {0.3, 0.3}};
  const OutputPipeline p = make(a);
  const cv::Mat src = ramp_image();
  Result<cv::Mat> out = p.align(0, src);
  ASSERT_TRUE(out.ok()) << out.status().to_string();
  double worst = 0;
  for (int y = 0; y < kSize.height; ++y)
    for (int x = 0; x < kSize.width; ++x)
      for (int pl = 0; pl < 3; ++pl) {
        // Inside the image the answer is simply the ramp at the source point.
        const cv::Point2d s = source_point(a[Channel::kR], kSize, {double(x), double(y)});
        const double want = (s.x >= 0 && s.y >= 0 && s.x <= 699 && s.y <= 349) ? ramp(pl, s.x, s.y) : expected(a[Channel::kR], pl, x, y);
        worst = std::max(worst, std::abs(out->at<cv::Vec3f>(y, x)[pl] - want));
      }
  EXPECT_LT(worst, 2e-6) << "float rounding only";
  // The source point moves 0.3 px less 0.1 % of the distance from the centre: check one by hand.
  const cv::Point2d s = source_point(a[Channel::kR], kSize, {0, 0});
  EXPECT_NEAR(s.x, 349.5 - (349.5 + 0.3) / 1.001, 1e-12);
}

TEST(Warp, EachChannelGetsItsOwnAlignmentAndOutsideIsBlack) {
  LayerAlignment a;
  a[Channel::kR] = {{1.004, 0.998}, {2.7, -1.4}};
  a[Channel::kG] = {{1, 1}, {0, 0}};
  a[Channel::kB] = {{0.995, 1.002}, {-3.3, 0.6}};
  const OutputPipeline p = make(a);
  Result<cv::Mat> out = p.align(0, ramp_image());
  ASSERT_TRUE(out.ok());
  double worst = 0;
  for (Channel c : kChannels) {
    const int pl = bgr_index(c);
    for (int y = 0; y < kSize.height; ++y)
      for (int x = 0; x < kSize.width; ++x) worst = std::max(worst, std::abs(out->at<cv::Vec3f>(y, x)[pl] - expected(a[c], pl, x, y)));
  }
  EXPECT_LT(worst, 2e-6);
  // Red is shifted right by ~2.7 px (and scaled): column 0 samples at x = -1.30, beyond the left
  // edge's last sample, so it is black; column 1 samples at -0.30, 70 % of the first column.
  const int r = bgr_index(Channel::kR);
  EXPECT_EQ(out->at<cv::Vec3f>(100, 0)[r], 0.0f);
  const cv::Point2d s1 = source_point(a[Channel::kR], kSize, {1, 100});
  ASSERT_NEAR(s1.x, -0.30, 0.01);
  EXPECT_NEAR(out->at<cv::Vec3f>(100, 1)[r], (1 + s1.x) * ramp(r, 0, s1.y), 1e-6);
  // Green is the identity: bit for bit.
  const cv::Mat src = ramp_image();
  for (int y = 0; y < kSize.height; y += 7)
    for (int x = 0; x < kSize.width; x += 5) EXPECT_EQ(out->at<cv::Vec3f>(y, x)[1], src.at<cv::Vec3f>(y, x)[1]);
}

TEST(Warp, MirrorFlipsComeAfterTheAlignment) {
  LayerAlignment a;
  for (Channel c : kChannels) a[c] = {{1.002, 0.999}, {0.6, 0.2}};
  const cv::Mat src = ramp_image();
  const cv::Mat plain = *make(a).align(0, src);
  const cv::Mat flipped_x = *make(a, true, false).align(0, src);
  const cv::Mat flipped_xy = *make(a, true, true).align(0, src);
  cv::Mat want_x, want_xy;
  cv::flip(plain, want_x, 1);
  cv::flip(plain, want_xy, -1);
  EXPECT_EQ(cv::norm(flipped_x, want_x, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(flipped_xy, want_xy, cv::NORM_INF), 0.0);
}

TEST(Warp, GreyInputFeedsAllThreeChannelWarps) {
  LayerAlignment a;
  a[Channel::kR].offset = {1.0, 0.0};
  const OutputPipeline p = make(a);
  cv::Mat grey(kSize, CV_32FC1, cv::Scalar(0));
  grey.at<float>(100, 300) = 1.0f;
  const cv::Mat out = *p.align(0, grey);
  EXPECT_EQ(out.at<cv::Vec3f>(100, 300), cv::Vec3f(1, 1, 0));  // b, g in place; r moved right
  EXPECT_EQ(out.at<cv::Vec3f>(100, 301), cv::Vec3f(0, 0, 1));
}

TEST(Pipeline, EncodedOutputIsTheEncodedAlignment) {
  LayerAlignment a;
  a[Channel::kR] = {{1.001, 1.001}, {0.3, 0.3}};
  a[Channel::kB] = {{0.999, 1.0}, {-0.7, 0.1}};
  const OutputPipeline p = make(a, true);
  const cv::Mat src = ramp_image();
  const cv::Mat aligned = *p.align(0, src);
  cv::Mat codes;
  ASSERT_TRUE(p.process(0, src, 0, codes).ok());
  ASSERT_EQ(codes.type(), CV_8UC3);
  int mismatches = 0;
  for (int y = 0; y < kSize.height; ++y)
    for (int x = 0; x < kSize.width; ++x)
      for (int pl = 0; pl < 3; ++pl)
        mismatches += codes.at<cv::Vec3b>(y, x)[pl] != encode_8bit(aligned.at<cv::Vec3f>(y, x)[pl], TransferFunction::kSrgb);
  EXPECT_EQ(mismatches, 0);
}

TEST(Pipeline, FrameOfTwoLayersEqualsLayerByLayer) {
  OutputPipelineOptions o;
  LayerAlignment a0, a1;
  a0[Channel::kR] = {{1.001, 1.001}, {0.3, 0.3}};
  a1[Channel::kB] = {{0.998, 1.003}, {-1.2, 0.9}};
  o.panels = {{kSize, false, false, a0}, {kSize, true, false, a1}};
  o.threads = 2;
  o.dither = DitherMode::kOrdered;
  Result<OutputPipeline> p = OutputPipeline::create(o);
  ASSERT_TRUE(p.ok());
  const cv::Mat src = ramp_image();
  std::vector<cv::Mat> frame;
  ASSERT_TRUE(p->process_frame({src, src}, 17, frame).ok());
  for (size_t i = 0; i < 2; ++i) {
    cv::Mat one;
    ASSERT_TRUE(p->process(i, src, 17, one).ok());
    EXPECT_EQ(cv::norm(frame[i], one, cv::NORM_INF), 0.0) << "layer " << i;
  }
}

TEST(Pipeline, BadInputIsRefusedAndNamed) {
  OutputPipelineOptions o;
  EXPECT_EQ(OutputPipeline::create(o).status().code(), ErrorCode::kInvalidArgument);
  o.panels.push_back({cv::Size(0, 10), false, false, {}});
  EXPECT_NE(OutputPipeline::create(o).status().message().find("panels[0].size"), std::string::npos);
  o.panels[0].size = kSize;
  o.panels[0].alignment[Channel::kG].scale = {0.1, 1};
  EXPECT_NE(OutputPipeline::create(o).status().message().find("panels[0].alignment.g.scale"), std::string::npos);
  o.panels[0].alignment = {};
  Result<OutputPipeline> p = OutputPipeline::create(o);
  ASSERT_TRUE(p.ok());
  cv::Mat codes;
  EXPECT_NE(p->process(0, cv::Mat(10, 10, CV_32FC3), 0, codes).message().find("10x10"), std::string::npos);
  EXPECT_NE(p->process(0, cv::Mat(kSize, CV_8UC3), 0, codes).message().find("CV_32FC3"), std::string::npos);
  EXPECT_EQ(p->process(3, cv::Mat(kSize, CV_32FC3), 0, codes).code(), ErrorCode::kInvalidArgument);
  std::vector<cv::Mat> frame;
  EXPECT_EQ(p->process_frame({}, 0, frame).code(), ErrorCode::kInvalidArgument);
  LayerAlignment bad;
  bad[Channel::kR].offset = {1e9, 0};
  EXPECT_FALSE(p->set_alignment(0, bad).ok());
  EXPECT_TRUE(p->options().panels[0].alignment.is_identity()) << "a refused alignment changes nothing";
}

}  // namespace
}  // namespace fro::display
