#include "capture/frame_ops.h"

#include <gtest/gtest.h>

#include <deque>

namespace fro::capture {
namespace {

// A camera that hands out a scripted sequence: images, or timeouts where the script holds an empty Mat.
class ScriptedCamera final : public Camera {
 public:
  explicit ScriptedCamera(std::deque<cv::Mat> script) : script_(std::move(script)) {}
  Status configure(const CameraSettings&) override { return Status::Ok(); }
  CameraInfo info() const override { return {}; }
  Status start() override { return Status::Ok(); }
  Status trigger() override {
    ++triggers;
    return Status::Ok();
  }
  Result<Frame> grab(std::chrono::milliseconds) override {
    if (script_.empty()) return Disconnected("script ended");
    cv::Mat next = script_.front();
    script_.pop_front();
    if (next.empty()) {
      ++stats_.timeouts;
      return Timeout("scripted timeout");
    }
    ++stats_.frames;
    Frame f;
    f.image = next;
    f.timestamp_ns = 1000 * static_cast<int64_t>(stats_.frames);
    f.frame_id = stats_.frames;
    return f;
  }
  Status stop() override { return Status::Ok(); }
  CaptureStats stats() const override { return stats_; }
  int triggers = 0;

 private:
  std::deque<cv::Mat> script_;
  CaptureStats stats_;
};

TEST(ToLinearFloat, ScalesByTheTypesFullScale) {
  cv::Mat m8(1, 2, CV_8UC1);
  m8.at<uint8_t>(0, 0) = 255;
  m8.at<uint8_t>(0, 1) = 51;
  auto f8 = to_linear_float(m8);
  ASSERT_TRUE(f8.ok());
  EXPECT_FLOAT_EQ(f8->at<float>(0, 0), 1.0f);
  EXPECT_FLOAT_EQ(f8->at<float>(0, 1), 0.2f);
  cv::Mat m16(1, 1, CV_16UC1, cv::Scalar(65535));
  EXPECT_FLOAT_EQ(to_linear_float(m16)->at<float>(0, 0), 1.0f);
  EXPECT_EQ(to_linear_float(cv::Mat(2, 2, CV_8UC3))->type(), CV_32FC3);
  EXPECT_FALSE(to_linear_float(cv::Mat()).ok());
  EXPECT_FALSE(to_linear_float(cv::Mat(2, 2, CV_8UC2)).ok());
  EXPECT_FALSE(to_linear_float(cv::Mat(2, 2, CV_64FC1)).ok());
}

TEST(FrameAverager, MeanAndSpreadOfKnownFrames) {
  FrameAverager avg;
  EXPECT_EQ(avg.mean().status().code(), ErrorCode::kFailedPrecondition);
  // Pixel 0 alternates 100/200 (mean 150, sd 50), pixel 1 stays at 60000 of 65535.
  for (int i = 0; i < 10; ++i) {
    cv::Mat f(1, 2, CV_16UC1);
    f.at<uint16_t>(0, 0) = i % 2 ? 200 : 100;
    f.at<uint16_t>(0, 1) = 60000;
    ASSERT_TRUE(avg.add(f).ok());
  }
  EXPECT_EQ(avg.count(), 10);
  auto mean = avg.mean();
  auto sd = avg.standard_deviation();
  ASSERT_TRUE(mean.ok() && sd.ok());
  EXPECT_NEAR(mean->at<float>(0, 0), 150.0 / 65535, 1e-7);
  EXPECT_NEAR(mean->at<float>(0, 1), 60000.0 / 65535, 1e-7);
  EXPECT_NEAR(sd->at<float>(0, 0), 50.0 / 65535, 1e-7);
  EXPECT_NEAR(sd->at<float>(0, 1), 0.0, 1e-7);
}

TEST(FrameAverager, RefusesAFrameOfAnotherSizeOrType) {
  FrameAverager avg;
  ASSERT_TRUE(avg.add(cv::Mat(4, 4, CV_8UC1, cv::Scalar(1))).ok());
  Status size = avg.add(cv::Mat(4, 5, CV_8UC1, cv::Scalar(1)));
  EXPECT_EQ(size.code(), ErrorCode::kInvalidArgument);
  EXPECT_NE(size.message().find("frame 1"), std::string::npos) << size.message();
  EXPECT_FALSE(avg.add(cv::Mat(4, 4, CV_16UC1, cv::Scalar(1))).ok());
  EXPECT_EQ(avg.count(), 1);
}

TEST(SubtractDark, ClampsAtZeroAndBroadcastsAMonoDark) {
  cv::Mat image(1, 2, CV_32FC3, cv::Scalar(0.5, 0.1, 0.9));
  cv::Mat dark(1, 2, CV_32FC1, cv::Scalar(0.2));
  auto out = subtract_dark(image, dark);
  ASSERT_TRUE(out.ok()) << out.status().to_string();
  const cv::Vec3f v = out->at<cv::Vec3f>(0, 1);
  EXPECT_NEAR(v[0], 0.3f, 1e-6);
  EXPECT_EQ(v[1], 0.0f);
  EXPECT_NEAR(v[2], 0.7f, 1e-6);
  EXPECT_FALSE(subtract_dark(image, cv::Mat(1, 3, CV_32FC1, cv::Scalar(0))).ok());
  EXPECT_FALSE(subtract_dark(cv::Mat(1, 2, CV_8UC1), cv::Mat(1, 2, CV_8UC1)).ok());
  EXPECT_FALSE(subtract_dark(cv::Mat(1, 2, CV_32FC1), cv::Mat(1, 2, CV_32FC3)).ok());
}

TEST(CaptureAverage, AveragesTheRequestedFramesAcrossTimeouts) {
  std::deque<cv::Mat> script;
  script.push_back(cv::Mat(2, 2, CV_8UC1, cv::Scalar(10)));
  script.push_back(cv::Mat());  // a timeout, tolerated
  script.push_back(cv::Mat(2, 2, CV_8UC1, cv::Scalar(20)));
  script.push_back(cv::Mat(2, 2, CV_8UC1, cv::Scalar(60)));
  script.push_back(cv::Mat(2, 2, CV_8UC1, cv::Scalar(255)));  // not asked for
  ScriptedCamera cam(script);
  AverageOptions o;
  o.count = 3;
  o.software_trigger = true;
  auto sum = capture_average(cam, o);
  ASSERT_TRUE(sum.ok()) << sum.status().to_string();
  EXPECT_EQ(sum->frames, 3);
  EXPECT_EQ(sum->timeouts, 1u);
  EXPECT_NEAR(sum->mean.at<float>(1, 1), 30.0 / 255, 1e-6);
  EXPECT_EQ(sum->first_timestamp_ns, 1000);
  EXPECT_EQ(sum->last_timestamp_ns, 3000);
  EXPECT_EQ(cam.triggers, 4);  // one per grab, the timed-out one included
}

TEST(CaptureAverage, TooManyTimeoutsFailSayingHowFarItGot) {
  std::deque<cv::Mat> script = {cv::Mat(2, 2, CV_8UC1, cv::Scalar(1)), cv::Mat(), cv::Mat()};
  ScriptedCamera cam(script);
  AverageOptions o;
  o.count = 4;
  o.max_timeouts = 1;
  auto sum = capture_average(cam, o);
  ASSERT_FALSE(sum.ok());
  EXPECT_EQ(sum.status().code(), ErrorCode::kTimeout);
  EXPECT_NE(sum.status().message().find("frame 2 of 4"), std::string::npos) << sum.status().message();
}

TEST(CaptureAverage, OptionsAreValidatedFirst) {
  ScriptedCamera cam({});
  AverageOptions o;
  o.count = 0;
  EXPECT_EQ(capture_average(cam, o).status().code(), ErrorCode::kInvalidArgument);
  o = {};
  o.frame_timeout = std::chrono::milliseconds(0);
  EXPECT_EQ(capture_average(cam, o).status().code(), ErrorCode::kInvalidArgument);
}

}  // namespace
}  // namespace fro::capture
