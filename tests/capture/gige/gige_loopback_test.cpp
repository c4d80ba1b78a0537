// The Aravis backend over real GigE Vision on loopback: each test starts arv-fake-gv-camera-0.8 on
// 127.0.0.1 (optionally dropping packets with -r) and stops it by pid.
#include <gtest/gtest.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "capture/aravis/aravis_camera.h"
#include "fake_ramp.h"

extern char** environ;

namespace fro::capture {
namespace {

using std::chrono::milliseconds;
using testing::ramp_mismatches;
constexpr const char* kFakeGvCamera = "arv-fake-gv-camera-0.8";

bool on_path(const std::string& tool) {
  const std::string command = "command -v " + tool + " >/dev/null 2>&1";
  return std::system(command.c_str()) == 0;
}

class GigeLoopback : public ::testing::Test {
 protected:
  // Starts the fake camera; loss_per_thousand > 0 drops that share of stream packets.
  void start_camera(int loss_per_thousand = 0) {
    if (!on_path(kFakeGvCamera)) GTEST_SKIP() << kFakeGvCamera << " is not installed (Debian package aravis-tools)";
    std::vector<std::string> args = {kFakeGvCamera, "-i", "127.0.0.1"};
    if (loss_per_thousand > 0) {
      args.push_back("-r");
      args.push_back(std::to_string(loss_per_thousand));
    }
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    // Another process may still hold 127.0.0.1:3956 for a moment: retry for up to 10 s.
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    for (;;) {
      ASSERT_EQ(posix_spawnp(&pid_, kFakeGvCamera, nullptr, nullptr, argv.data(), environ), 0);
      std::this_thread::sleep_for(milliseconds(300));
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == 0) break;  // still running: it holds the port
      pid_ = -1;
      if (std::chrono::steady_clock::now() > give_up)
        GTEST_SKIP() << kFakeGvCamera << " could not bind 127.0.0.1:3956 for 10 s (another GigE fake camera holds it)";
      std::this_thread::sleep_for(milliseconds(500));
    }
  }

  std::unique_ptr<Camera> open_camera() {
    // The control channel answers as soon as the process is up; allow a loaded machine a few tries.
    Status last;
    for (int attempt = 0; attempt < 10; ++attempt) {
      auto cam = open_aravis_camera("127.0.0.1");
      if (cam.ok()) return std::move(cam).value();
      last = cam.status();
      std::this_thread::sleep_for(milliseconds(300));
    }
    ADD_FAILURE() << last.to_string();
    return nullptr;
  }

  void stop_camera() {
    if (pid_ <= 0) return;
    kill(pid_, SIGTERM);
    for (int i = 0; i < 50; ++i) {
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) {
        pid_ = -1;
        return;
      }
      std::this_thread::sleep_for(milliseconds(100));
    }
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
    pid_ = -1;
  }

  void TearDown() override { stop_camera(); }

  pid_t pid_ = -1;
};

TEST_F(GigeLoopback, Mono8At700x350StreamsTheRamp) {
  start_camera();
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 700, 350);
  s.frame_rate_hz = 50;
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->info().model, "Fake");
  ASSERT_TRUE(cam->start().ok());
  int64_t last_ts = 0;
  for (int i = 0; i < 20; ++i) {
    auto f = cam->grab(milliseconds(5000));
    ASSERT_TRUE(f.ok()) << "frame " << i << ": " << f.status().to_string();
    ASSERT_EQ(f->image.size(), cv::Size(700, 350));
    ASSERT_EQ(ramp_mismatches(f->image, f->frame_id), 0) << "frame id " << f->frame_id;
    EXPECT_GT(f->timestamp_ns, last_ts);
    last_ts = f->timestamp_ns;
  }
  ASSERT_TRUE(cam->stop().ok());
  EXPECT_EQ(cam->stats().frames, 20u);
}

TEST_F(GigeLoopback, Mono16At1280x720StreamsTheRamp) {
  start_camera();
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono16;
  s.region = cv::Rect(0, 0, 1280, 720);
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  for (int i = 0; i < 5; ++i) {
    auto f = cam->grab(milliseconds(5000));
    ASSERT_TRUE(f.ok()) << "frame " << i << ": " << f.status().to_string();
    ASSERT_EQ(f->image.type(), CV_16UC1);
    ASSERT_EQ(f->image.size(), cv::Size(1280, 720));
    ASSERT_EQ(ramp_mismatches(f->image, f->frame_id), 0) << "frame id " << f->frame_id;
  }
}

TEST_F(GigeLoopback, SoftwareTriggerGatesTheFrames) {
  start_camera();
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.region = cv::Rect(0, 0, 64, 64);
  s.trigger = TriggerMode::kSoftware;
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  auto none = cam->grab(milliseconds(400));
  EXPECT_EQ(none.status().code(), ErrorCode::kTimeout) << "a frame came without a trigger";
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(cam->trigger().ok());
    auto f = cam->grab(milliseconds(5000));
    ASSERT_TRUE(f.ok()) << "triggered frame " << i << ": " << f.status().to_string();
    EXPECT_EQ(ramp_mismatches(f->image, f->frame_id), 0);
  }
}

TEST_F(GigeLoopback, HardwareTriggerWaitsForTheLine) {
  start_camera();
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.region = cv::Rect(0, 0, 64, 64);
  s.trigger = TriggerMode::kHardware;
  s.trigger_source = "Line0";
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  // Nothing drives Line0 on loopback: the grab must end in a Timeout, on time.
  const auto t0 = std::chrono::steady_clock::now();
  auto none = cam->grab(milliseconds(500));
  EXPECT_EQ(none.status().code(), ErrorCode::kTimeout);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
}

TEST_F(GigeLoopback, PacketLossIsReportedAndNoCorruptFrameIsDelivered) {
  start_camera(/*loss_per_thousand=*/20);
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 256, 128);  // ~24 packets a frame: most frames lose none, some lose one
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  int delivered = 0;
  for (int i = 0; i < 25; ++i) {
    auto f = cam->grab(milliseconds(2000));
    if (!f.ok()) {
      ASSERT_EQ(f.status().code(), ErrorCode::kTimeout) << f.status().to_string();
      continue;
    }
    ++delivered;
    ASSERT_EQ(ramp_mismatches(f->image, f->frame_id), 0) << "a frame with lost packets was delivered, id " << f->frame_id;
  }
  ASSERT_TRUE(cam->stop().ok());
  const CaptureStats st = cam->stats();
  EXPECT_GT(delivered, 0);
  // At 2 % loss about every third frame loses a packet. It is either resent (and the frame completes)
  // or the frame is counted incomplete; either must show in the statistics.
  std::printf("delivered %d, incomplete %llu, dropped %llu, resent %llu, missing %llu, timeouts %llu\n", delivered,
              (unsigned long long)st.incomplete, (unsigned long long)st.dropped, (unsigned long long)st.resent_packets,
              (unsigned long long)st.missing_packets, (unsigned long long)st.timeouts);
  EXPECT_GT(st.resent_packets + st.missing_packets + st.incomplete, 0u)
      << "resent " << st.resent_packets << " missing " << st.missing_packets << " incomplete " << st.incomplete;
  EXPECT_EQ(st.frames, static_cast<uint64_t>(delivered));
  // Frames are lost to incompleteness here, not dropped: the id sequence must account for them, not
  // count them twice (nor misread a lost leader's id as a jump of 65535).
  EXPECT_LE(st.dropped, 2u);
}

TEST_F(GigeLoopback, ACameraThatDiesMidStreamEndsInAnErrorNotAHang) {
  start_camera();
  auto cam = open_camera();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.region = cv::Rect(0, 0, 64, 64);
  ASSERT_TRUE(cam->configure(s).ok());
  ASSERT_TRUE(cam->start().ok());
  ASSERT_TRUE(cam->grab(milliseconds(5000)).ok());
  stop_camera();
  const auto t0 = std::chrono::steady_clock::now();
  Status last;
  for (int i = 0; i < 5; ++i) {  // frames already in flight may still arrive
    auto f = cam->grab(milliseconds(1000));
    if (!f.ok()) {
      last = f.status();
      break;
    }
  }
  EXPECT_TRUE(last.code() == ErrorCode::kTimeout || last.code() == ErrorCode::kDisconnected) << last.to_string();
  (void)cam->stop();
  cam.reset();  // closing a camera whose peer is gone must not hang either
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(30));
}

}  // namespace
}  // namespace fro::capture
