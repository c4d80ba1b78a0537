#include "display/gamma.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace fro::display {
namespace {

constexpr TransferFunction kAll[] = {TransferFunction::kSrgb, TransferFunction::kGamma22, TransferFunction::kLinear};

TEST(Gamma, ContinuousRoundTrip) {
  for (TransferFunction tf : kAll)
    for (int i = 0; i <= 1000; ++i) {
      const double l = i / 1000.0;
      EXPECT_NEAR(decode(encode(l, tf), tf), l, 1e-12) << transfer_function_name(tf) << " at " << l;
    }
}

TEST(Gamma, SrgbMatchesTheStandardAtKnownPoints) {
  EXPECT_NEAR(encode(0.0031308, TransferFunction::kSrgb), 0.0404500, 1e-6);  // the knee
  EXPECT_NEAR(encode(0.18, TransferFunction::kSrgb), 0.4613561, 1e-6);       // mid grey
  EXPECT_NEAR(decode(0.5, TransferFunction::kSrgb), 0.2140411, 1e-6);
  EXPECT_NEAR(encode(0.5, TransferFunction::kGamma22), std::pow(0.5, 1 / 2.2), 1e-15);
  EXPECT_EQ(encode(-1, TransferFunction::kSrgb), 0.0);
  EXPECT_EQ(encode(2, TransferFunction::kSrgb), 1.0);
  EXPECT_EQ(encode(std::nan(""), TransferFunction::kSrgb), 0.0);
}

TEST(Gamma, EightBitRoundTripIsExactForEveryCode) {
  for (TransferFunction tf : kAll)
    for (int c = 0; c < 256; ++c)
      EXPECT_EQ(encode_8bit(decode_8bit(static_cast<uint8_t>(c), tf), tf), c) << transfer_function_name(tf) << " code " << c;
}

TEST(Gamma, EightBitIsRoundingOfTheContinuousCode) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (TransferFunction tf : kAll)
    for (int i = 0; i < 20000; ++i) {
      const float l = u(rng) * u(rng);  // denser near black, where gamma 2.2 crowds its codes
      const double e = 255 * encode(l, tf);
      const int c = encode_8bit(l, tf);
      EXPECT_LE(std::abs(c - e), 0.5 + 1e-9) << transfer_function_name(tf) << " L=" << l;
    }
}

TEST(Gamma, EncoderTablesEqualTheReferenceEverywhere) {
  // A sweep over floats plus both neighbours of every threshold: the table path must equal the search.
  for (TransferFunction tf : kAll) {
    Encoder enc(tf, DitherMode::kNone);
    std::vector<float> values;
    for (int i = 0; i <= 1000000; ++i) values.push_back(static_cast<float>(i) / 1000000.0f);
    for (int c = 0; c < 256; ++c) {
      const double t = decode((c + 0.5) / 255.0, tf);
      const float f = static_cast<float>(t);
      for (float v : {f, std::nextafter(f, 0.0f), std::nextafter(f, 2.0f)}) values.push_back(v);
    }
    values.push_back(-0.5f);
    values.push_back(1.5f);
    values.push_back(std::nanf(""));
    std::vector<uint8_t> out(values.size());
    enc.encode_row(values.data(), static_cast<int>(values.size()), out.data(), 1, 0, 0, 0, 0);
    int mismatches = 0;
    for (size_t i = 0; i < values.size(); ++i) mismatches += out[i] != encode_8bit(values[i], tf);
    EXPECT_EQ(mismatches, 0) << transfer_function_name(tf);
  }
}

// Mean code of a constant image, dithered.
double mean_code(const Encoder& enc, float level, cv::Size size, uint64_t frame) {
  cv::Mat img(size, CV_32FC1, cv::Scalar(level));
  Result<cv::Mat> codes = enc.encode_image(img, frame);
  EXPECT_TRUE(codes.ok());
  return cv::mean(*codes)[0];
}

TEST(Dither, OrderedAndNoiseAreUnbiasedWhereRoundingIsNot) {
  const cv::Size size(256, 128);  // whole 8x8 tiles
  for (TransferFunction tf : {TransferFunction::kSrgb, TransferFunction::kGamma22}) {
    Encoder none(tf, DitherMode::kNone), ordered(tf, DitherMode::kOrdered), noise(tf, DitherMode::kNoise);
    double worst_rounding = 0;
    for (float level : {0.01f, 0.05f, 0.1234f, 0.3f, 0.5f, 0.77f}) {
      const double exact = 255 * encode(level, tf);
      worst_rounding = std::max(worst_rounding, std::abs(mean_code(none, level, size, 0) - exact));
      // Bayer tiles hold 64 thresholds, so the mean is exact to 1/64 of the fractional part's grid.
      EXPECT_NEAR(mean_code(ordered, level, size, 3), exact, 1.0 / 64 + 0.01) << transfer_function_name(tf) << " " << level;
      // Uniform thresholds: each code is e's floor plus a Bernoulli(frac e); sd of the mean <= 0.5/sqrt(N).
      EXPECT_NEAR(mean_code(noise, level, size, 5), exact, 5 * 0.5 / std::sqrt(size.area())) << transfer_function_name(tf) << " " << level;
    }
    EXPECT_GT(worst_rounding, 0.2) << "the levels chosen should fall between codes, or the test proves nothing";
  }
}

TEST(Dither, EveryCodeIsOneOfTheTwoNeighbours) {
  Encoder noise(TransferFunction::kSrgb, DitherMode::kNoise);
  const float level = 0.2f;
  const double e = 255 * encode(level, TransferFunction::kSrgb);
  cv::Mat img(64, 64, CV_32FC1, cv::Scalar(level));
  Result<cv::Mat> codes = noise.encode_image(img, 9);
  ASSERT_TRUE(codes.ok());
  double lo, hi;
  cv::minMaxLoc(*codes, &lo, &hi);
  EXPECT_EQ(lo, std::floor(e));
  EXPECT_EQ(hi, std::floor(e) + 1);
}

TEST(Dither, PatternMovesFromFrameToFrameAndTemporalMeanIsUnbiased) {
  Encoder ordered(TransferFunction::kSrgb, DitherMode::kOrdered);
  const float level = 0.3f;
  const double e = 255 * encode(level, TransferFunction::kSrgb);
  cv::Mat img(8, 8, CV_32FC1, cv::Scalar(level));
  cv::Mat a = *ordered.encode_image(img, 0), b = *ordered.encode_image(img, 1);
  EXPECT_GT(cv::norm(a, b, cv::NORM_L1), 0) << "the ordered pattern should shift between frames";
  // One pixel over 64 frames sees every threshold of the tile (the shifts cycle through it).
  cv::Mat one(1, 1, CV_32FC1, cv::Scalar(level));
  double sum = 0;
  const int frames = 64;
  for (int f = 0; f < frames; ++f) sum += (*ordered.encode_image(one, f)).at<uint8_t>(0, 0);
  EXPECT_NEAR(sum / frames, e, 0.1);
}

TEST(Encoder, DecodeImageInvertsEncodeWithinHalfACode) {
  Encoder enc(TransferFunction::kSrgb);
  cv::Mat img(16, 16, CV_32FC3);
  cv::randu(img, 0.0f, 1.0f);
  Result<cv::Mat> codes = enc.encode_image(img);
  ASSERT_TRUE(codes.ok());
  Result<cv::Mat> back = enc.decode_image(*codes);
  ASSERT_TRUE(back.ok());
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 16; ++x)
      for (int c = 0; c < 3; ++c) {
        const double e0 = 255 * encode(img.at<cv::Vec3f>(y, x)[c], TransferFunction::kSrgb);
        const double e1 = 255 * encode(back->at<cv::Vec3f>(y, x)[c], TransferFunction::kSrgb);
        EXPECT_NEAR(e1, e0, 0.5 + 1e-4);
      }
}

TEST(Encoder, RefusesWrongTypesAndNames) {
  Encoder enc;
  EXPECT_EQ(enc.encode_image(cv::Mat(4, 4, CV_8UC3)).status().code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(enc.encode_image(cv::Mat()).status().code(), ErrorCode::kInvalidArgument);
  EXPECT_EQ(enc.decode_image(cv::Mat(4, 4, CV_32FC1)).status().code(), ErrorCode::kInvalidArgument);
  EXPECT_FALSE(parse_transfer_function("rec709", "--gamma").ok());
  EXPECT_NE(parse_transfer_function("rec709", "--gamma").status().message().find("--gamma"), std::string::npos);
  EXPECT_EQ(*parse_transfer_function("sRGB", "x"), TransferFunction::kSrgb);
  EXPECT_EQ(*parse_dither_mode("ordered", "x"), DitherMode::kOrdered);
  EXPECT_FALSE(parse_dither_mode("floyd", "--dither").ok());
}

}  // namespace
}  // namespace fro::display
