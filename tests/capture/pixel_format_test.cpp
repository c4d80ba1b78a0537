#include <gtest/gtest.h>

#include "capture/camera.h"

namespace fro::capture {
namespace {

TEST(PixelFormat, NamesRoundTrip) {
  for (PixelFormat f : {PixelFormat::kMono8, PixelFormat::kMono16, PixelFormat::kRgb8, PixelFormat::kBayerRG8,
                        PixelFormat::kBayerGR8, PixelFormat::kBayerGB8, PixelFormat::kBayerBG8, PixelFormat::kYuyv,
                        PixelFormat::kMjpeg}) {
    auto parsed = parse_pixel_format(pixel_format_name(f));
    ASSERT_TRUE(parsed.ok()) << pixel_format_name(f);
    EXPECT_EQ(*parsed, f);
  }
  EXPECT_EQ(pixel_format_name(PixelFormat::kBayerRG8), "BayerRG8");
  EXPECT_EQ(pixel_format_bits(PixelFormat::kMono16), 16);
  EXPECT_EQ(pixel_format_bits(PixelFormat::kMono8), 8);
}

TEST(PixelFormat, UnknownNameIsRefusedWithTheList) {
  auto parsed = parse_pixel_format("Mono12");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(parsed.status().message().find("Mono12"), std::string::npos);
  EXPECT_NE(parsed.status().message().find("BayerRG8"), std::string::npos);
}

TEST(TriggerMode, NamesRoundTrip) {
  for (TriggerMode m : {TriggerMode::kFreeRun, TriggerMode::kSoftware, TriggerMode::kHardware})
    EXPECT_EQ(*parse_trigger_mode(trigger_mode_name(m)), m);
  EXPECT_FALSE(parse_trigger_mode("sometimes").ok());
}

TEST(CameraSettings, ValidateNamesTheBadField) {
  EXPECT_TRUE(validate(CameraSettings{}).ok());
  struct Case {
    CameraSettings settings;
    const char* names;
  };
  std::vector<Case> cases;
  CameraSettings s;
  s.exposure_us = -5;
  cases.push_back({s, "ExposureTime"});
  s = {};
  s.exposure_us = std::numeric_limits<double>::quiet_NaN();
  cases.push_back({s, "ExposureTime"});
  s = {};
  s.gain_db = std::numeric_limits<double>::infinity();
  cases.push_back({s, "Gain"});
  s = {};
  s.region = cv::Rect(0, 0, 0, 10);
  cases.push_back({s, "region"});
  s = {};
  s.region = cv::Rect(-1, 0, 10, 10);
  cases.push_back({s, "region"});
  s = {};
  s.buffer_count = 0;
  cases.push_back({s, "buffer_count"});
  s = {};
  s.buffer_count = 1000;
  cases.push_back({s, "buffer_count"});
  s = {};
  s.trigger = TriggerMode::kHardware;  // source still "Software"
  cases.push_back({s, "trigger_source"});
  for (const auto& c : cases) {
    Status st = validate(c.settings);
    ASSERT_FALSE(st.ok()) << c.names;
    EXPECT_EQ(st.code(), ErrorCode::kInvalidArgument);
    EXPECT_NE(st.message().find(c.names), std::string::npos) << st.message();
  }
}

TEST(CameraRegistry, HardwareBackendsAreRegisteredAndUnknownSchemesNamed) {
  CameraRegistry registry;
  add_hardware_backends(registry);
  const auto schemes = registry.schemes();
  EXPECT_NE(std::find(schemes.begin(), schemes.end(), "aravis"), schemes.end());
  EXPECT_NE(std::find(schemes.begin(), schemes.end(), "v4l2"), schemes.end());
  auto bad = registry.open("gopro:1");
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), ErrorCode::kNotFound);
  EXPECT_NE(bad.status().message().find("aravis"), std::string::npos);
  auto missing = registry.open("v4l2:/dev/video-does-not-exist");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), ErrorCode::kNotFound);
  EXPECT_FALSE(registry.open("no-scheme").ok());
}

}  // namespace
}  // namespace fro::capture
