#include "capture/pixel_decode.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

namespace fro::capture {
namespace {

// A raw Bayer mosaic of a uniform colour, laid out by the GenICam name: the name spells the 2x2 block
// at row 0, column 0 (BayerRG8: R G on row 0, G B on row 1).
std::vector<uint8_t> mosaic(const char* pattern, int w, int h, uint8_t r, uint8_t g, uint8_t b) {
  std::vector<uint8_t> raw(static_cast<size_t>(w * h));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const char c = pattern[(y % 2) * 2 + (x % 2)];
      raw[static_cast<size_t>(y * w + x)] = c == 'R' ? r : c == 'G' ? g : b;
    }
  return raw;
}

TEST(DecodePixels, BayerPatternsDemosaicToTheSceneColour) {
  struct Case {
    PixelFormat format;
    const char* layout;
  };
  for (const Case& c : {Case{PixelFormat::kBayerRG8, "RGGB"}, Case{PixelFormat::kBayerGR8, "GRBG"},
                        Case{PixelFormat::kBayerGB8, "GBRG"}, Case{PixelFormat::kBayerBG8, "BGGR"}}) {
    const int w = 16, h = 12;
    auto raw = mosaic(c.layout, w, h, 200, 100, 30);
    auto img = decode_pixels(c.format, raw.data(), raw.size(), w, h);
    ASSERT_TRUE(img.ok()) << img.status().to_string();
    ASSERT_EQ(img->type(), CV_8UC3);
    for (int y = 2; y < h - 2; ++y)
      for (int x = 2; x < w - 2; ++x) {
        const cv::Vec3b bgr = img->at<cv::Vec3b>(y, x);
        ASSERT_EQ(bgr, cv::Vec3b(30, 100, 200)) << pixel_format_name(c.format) << " at " << x << "," << y;
      }
  }
}

TEST(DecodePixels, Mono8HonoursTheStride) {
  const int w = 5, h = 3, stride = 8;
  std::vector<uint8_t> raw(stride * h, 0xEE);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) raw[y * stride + x] = static_cast<uint8_t>(10 * y + x);
  auto img = decode_pixels(PixelFormat::kMono8, raw.data(), raw.size(), w, h, stride);
  ASSERT_TRUE(img.ok());
  ASSERT_EQ(img->type(), CV_8UC1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) EXPECT_EQ(img->at<uint8_t>(y, x), 10 * y + x);
}

TEST(DecodePixels, Mono16IsLittleEndian) {
  const uint8_t raw[] = {0x34, 0x12, 0xFF, 0xFF, 0x00, 0x01, 0x01, 0x00};
  auto img = decode_pixels(PixelFormat::kMono16, raw, sizeof raw, 2, 2);
  ASSERT_TRUE(img.ok());
  ASSERT_EQ(img->type(), CV_16UC1);
  EXPECT_EQ(img->at<uint16_t>(0, 0), 0x1234);
  EXPECT_EQ(img->at<uint16_t>(0, 1), 0xFFFF);
  EXPECT_EQ(img->at<uint16_t>(1, 0), 0x0100);
  EXPECT_EQ(img->at<uint16_t>(1, 1), 0x0001);
}

TEST(DecodePixels, Rgb8BecomesBgr) {
  const uint8_t raw[] = {255, 0, 0, 0, 0, 255};
  auto img = decode_pixels(PixelFormat::kRgb8, raw, sizeof raw, 2, 1);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(img->at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(img->at<cv::Vec3b>(0, 1), cv::Vec3b(255, 0, 0));
}

TEST(DecodePixels, YuyvNeutralChromaIsGrey) {
  const uint8_t raw[] = {16, 128, 235, 128};  // Y0 U Y1 V: black and white, no colour
  auto img = decode_pixels(PixelFormat::kYuyv, raw, sizeof raw, 2, 1);
  ASSERT_TRUE(img.ok());
  const cv::Vec3b dark = img->at<cv::Vec3b>(0, 0), light = img->at<cv::Vec3b>(0, 1);
  EXPECT_LE(dark[0], 2);
  EXPECT_GE(light[0], 253);
  EXPECT_EQ(dark[0], dark[2]);
  EXPECT_EQ(light[1], light[2]);
}

TEST(DecodePixels, MjpegDecodesAndItsSizeIsChecked) {
  cv::Mat src(24, 32, CV_8UC3, cv::Scalar(40, 90, 160));
  std::vector<uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", src, jpeg));
  auto img = decode_pixels(PixelFormat::kMjpeg, jpeg.data(), jpeg.size(), 32, 24);
  ASSERT_TRUE(img.ok()) << img.status().to_string();
  const cv::Scalar mean = cv::mean(*img);
  EXPECT_NEAR(mean[0], 40, 3);
  EXPECT_NEAR(mean[2], 160, 3);
  auto wrong_size = decode_pixels(PixelFormat::kMjpeg, jpeg.data(), jpeg.size(), 64, 48);
  EXPECT_EQ(wrong_size.status().code(), ErrorCode::kParse);
  auto truncated = decode_pixels(PixelFormat::kMjpeg, jpeg.data(), 20, 32, 24);
  EXPECT_EQ(truncated.status().code(), ErrorCode::kParse);
}

TEST(DecodePixels, ShortBuffersAreParseErrorsNotReadsPastTheEnd) {
  std::vector<uint8_t> raw(99);
  auto img = decode_pixels(PixelFormat::kMono8, raw.data(), raw.size(), 10, 10);
  ASSERT_FALSE(img.ok());
  EXPECT_EQ(img.status().code(), ErrorCode::kParse);
  EXPECT_NE(img.status().message().find("needs 100 bytes"), std::string::npos) << img.status().message();
  EXPECT_EQ(decode_pixels(PixelFormat::kMono8, raw.data(), raw.size(), 0, 10).status().code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(decode_pixels(PixelFormat::kYuyv, raw.data(), raw.size(), 3, 1).status().code(), ErrorCode::kParse);
}

}  // namespace
}  // namespace fro::capture
