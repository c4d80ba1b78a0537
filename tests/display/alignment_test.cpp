#include "display/alignment.h"

#include <cmath>

#include <gtest/gtest.h>

namespace fro::display {
namespace {

TEST(Alignment, SourceAndShownPointsAreInverse) {
  ChannelAlignment a;
  a.scale = {1.003, 0.997};
  a.offset = {0.4, -1.25};
  const cv::Size size(700, 350);
  for (cv::Point2d p : {cv::Point2d(0, 0), cv::Point2d(349.5, 174.5), cv::Point2d(699, 349), cv::Point2d(12.3, 300.7)}) {
    const cv::Point2d back = shown_point(a, size, source_point(a, size, p));
    EXPECT_NEAR(back.x, p.x, 1e-9);
    EXPECT_NEAR(back.y, p.y, 1e-9);
  }
  // The centre moves by the offset alone.
  const cv::Point2d c = shown_point(a, size, {349.5, 174.5});
  EXPECT_NEAR(c.x, 349.5 + 0.4, 1e-12);
  EXPECT_NEAR(c.y, 174.5 - 1.25, 1e-12);
}

TEST(Alignment, CancellingCorrectionUndoesTheOptics) {
  // Optics: y = k + m (x - k) + t; the correction applied first must leave the content in place.
  const cv::Point2d m(1.004, 0.996), t(0.8, -0.3);
  const ChannelAlignment a = ChannelAlignment::cancelling(m, t);
  const cv::Size size(700, 350);
  const cv::Point2d k(349.5, 174.5);
  for (cv::Point2d x : {cv::Point2d(10, 20), cv::Point2d(650, 300)}) {
    const cv::Point2d corrected = shown_point(a, size, x);  // where the content of x is drawn
    const cv::Point2d seen(k.x + m.x * (corrected.x - k.x) + t.x, k.y + m.y * (corrected.y - k.y) + t.y);
    EXPECT_NEAR(seen.x, x.x, 1e-9);
    EXPECT_NEAR(seen.y, x.y, 1e-9);
  }
}

TEST(Alignment, ValidateNamesTheBadField) {
  LayerAlignment l;
  l[Channel::kB].scale = {3.0, 1.0};
  Status s = validate(l, "layer 1");
  EXPECT_EQ(s.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(s.message().find("layer 1.b.scale"), std::string::npos) << s.message();
  l[Channel::kB].scale = {1.0, 1.0};
  l[Channel::kR].offset = {std::nan(""), 0};
  s = validate(l, "layer 0");
  EXPECT_NE(s.message().find("layer 0.r.offset"), std::string::npos) << s.message();
  EXPECT_TRUE(validate(LayerAlignment{}, "x").ok());
}

TEST(Alignment, JsonRoundTripAndStrictReading) {
  ColorAlignment a = ColorAlignment::identity(2);
  a.layers[1][Channel::kR] = {{1.002, 1.001}, {0.25, -0.5}};
  const nlohmann::json j = to_json(a);
  Result<ColorAlignment> back = color_alignment_from_json(j, "cal.json: alignment");
  ASSERT_TRUE(back.ok()) << back.status().to_string();
  ASSERT_EQ(back->layers.size(), 2u);
  EXPECT_EQ(back->layers[1][Channel::kR].scale, cv::Point2d(1.002, 1.001));
  EXPECT_EQ(back->layers[1][Channel::kR].offset, cv::Point2d(0.25, -0.5));
  EXPECT_TRUE(back->layers[0].is_identity());

  nlohmann::json bad = j;
  bad["layers"][1]["g"]["sclae"] = {1, 1};
  Result<ColorAlignment> r = color_alignment_from_json(bad, "cal.json: alignment");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("alignment.layers[1].g"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("sclae"), std::string::npos) << r.status().message();

  bad = j;
  bad["layers"][0]["b"]["scale"] = {1, 9};
  r = color_alignment_from_json(bad, "cal.json: alignment");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("layers[0].b.scale"), std::string::npos) << r.status().message();

  bad = j;
  bad["layers"][0]["r"]["offset"] = {1};
  EXPECT_FALSE(color_alignment_from_json(bad, "a").ok());
  bad = j;
  bad["layers"][0].erase("g");
  EXPECT_FALSE(color_alignment_from_json(bad, "a").ok());
}

TEST(Alignment, ChannelNames) {
  EXPECT_EQ(*parse_channel("R", "--channel"), Channel::kR);
  EXPECT_EQ(*parse_channel("blue", "--channel"), Channel::kB);
  Result<Channel> bad = parse_channel("x", "--channel");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("--channel"), std::string::npos);
  EXPECT_EQ(bgr_index(Channel::kR), 2);
  EXPECT_EQ(bgr_index(Channel::kB), 0);
}

}  // namespace
}  // namespace fro::display
