// The Aravis backend against Aravis's in-process fake camera ("Fake_1"), checked by frame content.
#include <gtest/gtest.h>

#include <chrono>

#include "capture/aravis/aravis_camera.h"
#include "fake_ramp.h"

namespace fro::capture {
namespace {

using std::chrono::milliseconds;
using testing::ramp_mismatches;

std::unique_ptr<Camera> open_fake() {
  auto cam = open_aravis_camera("Fake_1");
  EXPECT_TRUE(cam.ok()) << cam.status().to_string();
  return cam.ok() ? std::move(cam).value() : nullptr;
}

TEST(AravisFake, Mono8FramesMatchTheRampAndIdsAreConsecutive) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 64, 48);
  s.exposure_us = 10000;
  s.gain_db = 0;
  {
    Status configured = cam->configure(s);
    ASSERT_TRUE(configured.ok()) << configured.to_string();
  }
  const CameraInfo info = cam->info();
  EXPECT_EQ(info.width, 64);
  EXPECT_EQ(info.height, 48);
  EXPECT_EQ(info.device_format, "Mono8");
  EXPECT_NE(std::find(info.available_formats.begin(), info.available_formats.end(), "BayerRG8"), info.available_formats.end());
  ASSERT_TRUE(cam->start().ok());
  uint64_t previous = 0;
  for (int i = 0; i < 3; ++i) {
    auto f = cam->grab(milliseconds(3000));
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    ASSERT_EQ(f->image.type(), CV_8UC1);
    ASSERT_EQ(f->image.size(), cv::Size(64, 48));
    EXPECT_EQ(ramp_mismatches(f->image, f->frame_id), 0) << "frame " << f->frame_id;
    EXPECT_GT(f->timestamp_ns, 0);
    if (i > 0) {
      EXPECT_EQ(aravis_frames_missed(previous, f->frame_id), 0u);
    }
    previous = f->frame_id;
  }
  EXPECT_TRUE(cam->stop().ok());
  const CaptureStats st = cam->stats();
  EXPECT_EQ(st.frames, 3u);
  EXPECT_EQ(st.incomplete, 0u);
}

TEST(AravisFake, GainAndExposureReachThePixels) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 32, 16);
  s.gain_db = 1.0;             // the ramp's scale becomes 2
  s.exposure_us = 10000;
  {
    Status configured = cam->configure(s);
    ASSERT_TRUE(configured.ok()) << configured.to_string();
  }
  EXPECT_DOUBLE_EQ(cam->info().gain_db, 1.0);
  ASSERT_TRUE(cam->start().ok());
  auto f = cam->grab(milliseconds(3000));
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  EXPECT_EQ(ramp_mismatches(f->image, f->frame_id, 2.0), 0);
  EXPECT_GT(ramp_mismatches(f->image, f->frame_id, 1.0), 0);
}

TEST(AravisFake, Mono16CarriesTheSixteenBitRamp) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono16;
  s.region = cv::Rect(0, 0, 400, 200);  // wide enough for the ramp to wrap
  {
    Status configured = cam->configure(s);
    ASSERT_TRUE(configured.ok()) << configured.to_string();
  }
  EXPECT_EQ(cam->info().bits_per_sample, 16);
  ASSERT_TRUE(cam->start().ok());
  auto f = cam->grab(milliseconds(3000));
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  ASSERT_EQ(f->image.type(), CV_16UC1);
  EXPECT_EQ(f->source_format, PixelFormat::kMono16);
  EXPECT_EQ(ramp_mismatches(f->image, f->frame_id), 0);
}

TEST(AravisFake, ColourFormatsArriveAsBgr) {
  for (PixelFormat format : {PixelFormat::kRgb8, PixelFormat::kBayerRG8, PixelFormat::kBayerGB8}) {
    auto cam = open_fake();
    ASSERT_TRUE(cam);
    CameraSettings s;
    s.pixel_format = format;
    s.region = cv::Rect(0, 0, 64, 32);
    ASSERT_TRUE(cam->configure(s).ok()) << pixel_format_name(format);
    ASSERT_TRUE(cam->start().ok());
    auto f = cam->grab(milliseconds(3000));
    ASSERT_TRUE(f.ok()) << pixel_format_name(format) << ": " << f.status().to_string();
    EXPECT_EQ(f->image.type(), CV_8UC3);
    EXPECT_EQ(f->image.size(), cv::Size(64, 32));
    EXPECT_EQ(f->source_format, format);
    double lo = 0, hi = 0;
    cv::minMaxLoc(f->image.reshape(1), &lo, &hi);
    EXPECT_LT(lo, hi) << "a flat frame carries no pattern";
  }
}

// The in-process fake stream ignores triggers (frames flow regardless), so here only the
// configuration is checked; tests/capture/gige/ checks that a trigger gates the frames.
TEST(AravisFake, TriggerModesAreConfiguredAndReported) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.region = cv::Rect(0, 0, 32, 32);
  s.trigger = TriggerMode::kSoftware;
  {
    Status configured = cam->configure(s);
    ASSERT_TRUE(configured.ok()) << configured.to_string();
  }
  EXPECT_EQ(cam->info().trigger, TriggerMode::kSoftware);
  EXPECT_EQ(cam->info().trigger_source, "Software");
  EXPECT_EQ(cam->trigger().code(), ErrorCode::kFailedPrecondition);  // not started
  ASSERT_TRUE(cam->start().ok());
  EXPECT_TRUE(cam->trigger().ok());
  ASSERT_TRUE(cam->stop().ok());

  s.trigger = TriggerMode::kHardware;
  s.trigger_source = "Line0";
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->info().trigger, TriggerMode::kHardware);
  EXPECT_EQ(cam->info().trigger_source, "Line0");
  EXPECT_EQ(cam->trigger().code(), ErrorCode::kUnsupported);  // no software trigger in this mode

  s.trigger = TriggerMode::kFreeRun;
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->info().trigger, TriggerMode::kFreeRun);
  EXPECT_TRUE(cam->info().trigger_source.empty());
}

TEST(AravisFake, AGrabWithNothingComingTimesOutOnTime) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.region = cv::Rect(0, 0, 32, 32);
  s.frame_rate_hz = 1.0;  // one frame a second: a 100 ms grab right after start has none
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  (void)cam->grab(milliseconds(3000));  // the first frame, whenever it comes
  const auto t0 = std::chrono::steady_clock::now();
  auto none = cam->grab(milliseconds(100));
  const auto waited = std::chrono::steady_clock::now() - t0;
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().code(), ErrorCode::kTimeout);
  EXPECT_NE(none.status().message().find("100 ms"), std::string::npos) << none.status().message();
  EXPECT_GE(waited, milliseconds(90));
  EXPECT_LT(waited, milliseconds(2000)) << "the timeout must bound the wait";
  EXPECT_EQ(cam->stats().timeouts, 1u);
  EXPECT_EQ(cam->grab(milliseconds(-1)).status().code(), ErrorCode::kInvalidArgument);
}

TEST(AravisFake, RequestsItCannotHonourAreErrorsNamingTheFeature) {
  auto cam = open_fake();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kYuyv;
  Status st = cam->configure(s);
  EXPECT_EQ(st.code(), ErrorCode::kUnsupported);
  EXPECT_NE(st.message().find("PixelFormat YUYV"), std::string::npos) << st.message();
  s = {};
  s.exposure_us = 1e9;
  st = cam->configure(s);
  EXPECT_EQ(st.code(), ErrorCode::kOutOfRange);
  EXPECT_NE(st.message().find("ExposureTime"), std::string::npos) << st.message();
  s = {};
  s.region = cv::Rect(100000, 0, 100, 100);
  EXPECT_EQ(cam->configure(s).code(), ErrorCode::kOutOfRange);
  s = {};
  s.trigger = TriggerMode::kHardware;
  s.trigger_source = "Line7";
  st = cam->configure(s);
  EXPECT_EQ(st.code(), ErrorCode::kUnsupported);
  EXPECT_NE(st.message().find("Line0"), std::string::npos) << st.message();
  s = {};
  s.focus_d = 2.0;
  EXPECT_EQ(cam->configure(s).code(), ErrorCode::kUnsupported);
  EXPECT_EQ(cam->grab(milliseconds(10)).status().code(), ErrorCode::kFailedPrecondition);
  EXPECT_EQ(cam->trigger().code(), ErrorCode::kUnsupported);
}

TEST(AravisFake, UnknownDeviceIsNotFound) {
  auto cam = open_aravis_camera("Fake_99");
  ASSERT_FALSE(cam.ok());
  EXPECT_EQ(cam.status().code(), ErrorCode::kNotFound);
  EXPECT_NE(cam.status().message().find("Fake_99"), std::string::npos);
}

TEST(AravisFrameIds, GapsCountAcrossTheSixteenBitWrap) {
  EXPECT_EQ(aravis_frames_missed(10, 11), 0u);
  EXPECT_EQ(aravis_frames_missed(10, 14), 3u);
  EXPECT_EQ(aravis_frames_missed(65535, 1), 0u);  // 0 is skipped
  EXPECT_EQ(aravis_frames_missed(65534, 2), 2u);  // 65535 and 1 lost
  EXPECT_EQ(aravis_frames_missed(7, 7), 0u);
  EXPECT_EQ(aravis_frames_missed(1u << 20, 5), 0u);  // a 64-bit counter that restarted
  EXPECT_EQ(aravis_frame_id_step(500, 499), -1);      // a late buffer, not a wrap
  EXPECT_EQ(aravis_frame_id_step(2, 65535), -2);      // late across the wrap
  EXPECT_EQ(aravis_frame_id_step(65535, 1), 1);
  EXPECT_EQ(aravis_frame_id_step(100000, 100003), 3);
}

}  // namespace
}  // namespace fro::capture
