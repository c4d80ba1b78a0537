// The V4L2 backend against a /dev/video0 emulated by umockdev: the node is a regular file (which
// mmap maps) and an ioctl handler in this process plays the driver. Runs under umockdev-wrapper
// (see tests/capture/CMakeLists.txt); without it every test skips.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/videodev2.h>
#include <time.h>
#include <umockdev.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <deque>
#include <mutex>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "capture/camera.h"
#include "capture/v4l2/v4l2_camera.h"

namespace fro::capture {
namespace {

using std::chrono::milliseconds;

constexpr uint32_t kMaxWidth = 640, kMaxHeight = 480;
constexpr uint32_t kGreyPadding = 16;  // GREY rows carry padding, so the stride path is exercised

uint8_t grey_value(int x, int y, uint32_t seq) { return static_cast<uint8_t>((x + 2 * y + static_cast<int>(seq)) % 256); }
uint8_t luma_value(int x, int y, uint32_t seq) { return static_cast<uint8_t>(16 + (x + y + static_cast<int>(seq)) % 220); }
int mjpeg_level(uint32_t seq) { return static_cast<int>(40 + (seq * 10) % 180); }

// The emulated driver. Its state is touched from umockdev's thread, so it is guarded by a mutex.
struct EmulatedCamera {
  std::mutex mutex;
  std::string node_path;  // the regular file behind /dev/video0
  std::vector<uint32_t> offered = {V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG, V4L2_PIX_FMT_GREY};
  v4l2_pix_format pix{};
  uint32_t buffer_count = 0;
  std::deque<uint32_t> queued;
  bool streaming = false;
  uint32_t sequence = 0;
  int dequeued = 0;
  int32_t exposure_100us = 100;
  v4l2_fract timeperframe{1, 30};
  // Faults to inject:
  int skip_sequence_every = 0;  // every Nth frame, one sequence number is skipped (a dropped frame)
  int error_every = 0;          // every Nth frame carries V4L2_BUF_FLAG_ERROR
  bool stalled = false;         // no frame is ever ready

  // Buffers sit in the node file at page-aligned offsets, as mmap needs (and real drivers give).
  off_t span() const {
    const off_t page = sysconf(_SC_PAGESIZE);
    return (static_cast<off_t>(pix.sizeimage) + page - 1) / page * page;
  }

  void negotiate(v4l2_pix_format& p) const {
    bool known = false;
    for (uint32_t f : offered) known |= f == p.pixelformat;
    if (!known) p.pixelformat = V4L2_PIX_FMT_YUYV;  // as real drivers do: fall back, never fail
    p.width = std::clamp<uint32_t>(p.width & ~1u, 2, kMaxWidth);
    p.height = std::clamp<uint32_t>(p.height, 1, kMaxHeight);
    p.field = V4L2_FIELD_NONE;
    if (p.pixelformat == V4L2_PIX_FMT_YUYV) p.bytesperline = p.width * 2;
    else if (p.pixelformat == V4L2_PIX_FMT_GREY) p.bytesperline = p.width + kGreyPadding;
    else p.bytesperline = 0;
    p.sizeimage = p.pixelformat == V4L2_PIX_FMT_MJPEG ? p.width * p.height * 2 : p.bytesperline * p.height;
    p.colorspace = V4L2_COLORSPACE_SRGB;
  }

  std::vector<uint8_t> render(uint32_t seq) const {
    const int w = static_cast<int>(pix.width), h = static_cast<int>(pix.height);
    std::vector<uint8_t> out;
    if (pix.pixelformat == V4L2_PIX_FMT_GREY) {
      out.assign(pix.sizeimage, 0xAB);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) out[y * pix.bytesperline + x] = grey_value(x, y, seq);
    } else if (pix.pixelformat == V4L2_PIX_FMT_YUYV) {
      out.assign(pix.sizeimage, 128);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) out[y * pix.bytesperline + 2 * x] = luma_value(x, y, seq);
    } else {
      const int level = mjpeg_level(seq);
      cv::Mat img(h, w, CV_8UC3, cv::Scalar(level, level / 2, 255 - level));
      cv::imencode(".jpg", img, out);
    }
    return out;
  }
};

template <typename T>
T* resolve(UMockdevIoctlClient* client, UMockdevIoctlData** data) {
  GError* error = nullptr;
  *data = umockdev_ioctl_data_resolve(umockdev_ioctl_client_get_arg(client), 0, sizeof(T), &error);
  if (*data == nullptr) {
    g_clear_error(&error);
    return nullptr;
  }
  return reinterpret_cast<T*>((*data)->data);
}

gboolean handle_ioctl(UMockdevIoctlBase*, UMockdevIoctlClient* client, gpointer user_data) {
  auto* cam = static_cast<EmulatedCamera*>(user_data);
  std::lock_guard<std::mutex> lock(cam->mutex);
  const unsigned long request = umockdev_ioctl_client_get_request(client);
  UMockdevIoctlData* data = nullptr;
  auto done = [&](long result, int err) {
    umockdev_ioctl_client_complete(client, result, err);
    return TRUE;
  };
  switch (request) {
    case VIDIOC_QUERYCAP: {
      auto* cap = resolve<v4l2_capability>(client, &data);
      if (!cap) return done(-1, EFAULT);
      std::memset(cap, 0, sizeof *cap);
      std::strcpy(reinterpret_cast<char*>(cap->driver), "fro-emulated");
      std::strcpy(reinterpret_cast<char*>(cap->card), "fro test camera");
      std::strcpy(reinterpret_cast<char*>(cap->bus_info), "platform:umockdev");
      cap->version = 0x050a00;
      cap->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
      cap->capabilities = cap->device_caps | V4L2_CAP_DEVICE_CAPS;
      return done(0, 0);
    }
    case VIDIOC_ENUM_FMT: {
      auto* desc = resolve<v4l2_fmtdesc>(client, &data);
      if (!desc) return done(-1, EFAULT);
      if (desc->type != V4L2_BUF_TYPE_VIDEO_CAPTURE || desc->index >= cam->offered.size()) return done(-1, EINVAL);
      desc->pixelformat = cam->offered[desc->index];
      desc->flags = desc->pixelformat == V4L2_PIX_FMT_MJPEG ? V4L2_FMT_FLAG_COMPRESSED : 0;
      std::snprintf(reinterpret_cast<char*>(desc->description), sizeof desc->description, "format %u", desc->index);
      return done(0, 0);
    }
    case VIDIOC_G_FMT:
    case VIDIOC_S_FMT:
    case VIDIOC_TRY_FMT: {
      auto* fmt = resolve<v4l2_format>(client, &data);
      if (!fmt || fmt->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return done(-1, EINVAL);
      if (request == VIDIOC_G_FMT) {
        fmt->fmt.pix = cam->pix;
        return done(0, 0);
      }
      if (request == VIDIOC_S_FMT && cam->buffer_count > 0) return done(-1, EBUSY);
      cam->negotiate(fmt->fmt.pix);
      if (request == VIDIOC_S_FMT) cam->pix = fmt->fmt.pix;
      return done(0, 0);
    }
    case VIDIOC_G_PARM:
    case VIDIOC_S_PARM: {
      auto* parm = resolve<v4l2_streamparm>(client, &data);
      if (!parm || parm->type != V4L2_BUF_TYPE_VIDEO_CAPTURE) return done(-1, EINVAL);
      if (request == VIDIOC_S_PARM && parm->parm.capture.timeperframe.denominator != 0) {
        // The emulated sensor has two rates: 30 and 60 Hz.
        const double hz = static_cast<double>(parm->parm.capture.timeperframe.denominator) / parm->parm.capture.timeperframe.numerator;
        cam->timeperframe = v4l2_fract{1, hz > 45 ? 60u : 30u};
      }
      std::memset(&parm->parm, 0, sizeof parm->parm);
      parm->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
      parm->parm.capture.timeperframe = cam->timeperframe;
      return done(0, 0);
    }
    case VIDIOC_QUERYCTRL: {
      auto* q = resolve<v4l2_queryctrl>(client, &data);
      if (!q) return done(-1, EFAULT);
      if (q->id != V4L2_CID_EXPOSURE_ABSOLUTE) return done(-1, EINVAL);
      q->type = V4L2_CTRL_TYPE_INTEGER;
      q->minimum = 1;
      q->maximum = 10000;
      q->step = 1;
      q->default_value = 100;
      q->flags = 0;
      return done(0, 0);
    }
    case VIDIOC_S_CTRL:
    case VIDIOC_G_CTRL: {
      auto* c = resolve<v4l2_control>(client, &data);
      if (!c) return done(-1, EFAULT);
      if (c->id == V4L2_CID_EXPOSURE_AUTO) return done(0, 0);
      if (c->id != V4L2_CID_EXPOSURE_ABSOLUTE) return done(-1, EINVAL);
      if (request == VIDIOC_S_CTRL) cam->exposure_100us = c->value;
      else c->value = cam->exposure_100us;
      return done(0, 0);
    }
    case VIDIOC_REQBUFS: {
      auto* req = resolve<v4l2_requestbuffers>(client, &data);
      if (!req || req->memory != V4L2_MEMORY_MMAP) return done(-1, EINVAL);
      if (cam->streaming) return done(-1, EBUSY);
      cam->buffer_count = std::min<uint32_t>(req->count, 16);
      req->count = cam->buffer_count;
      cam->queued.clear();
      // The node file backs the mmap: it must hold every buffer.
      if (truncate(cam->node_path.c_str(), std::max<off_t>(1, cam->buffer_count * cam->span())) != 0)
        return done(-1, EIO);
      return done(0, 0);
    }
    case VIDIOC_QUERYBUF:
    case VIDIOC_QBUF:
    case VIDIOC_DQBUF: {
      auto* buf = resolve<v4l2_buffer>(client, &data);
      if (!buf || buf->memory != V4L2_MEMORY_MMAP) return done(-1, EINVAL);
      if (request == VIDIOC_QUERYBUF || request == VIDIOC_QBUF) {
        if (buf->index >= cam->buffer_count) return done(-1, EINVAL);
        if (request == VIDIOC_QBUF) cam->queued.push_back(buf->index);
        buf->length = cam->pix.sizeimage;
        buf->m.offset = static_cast<uint32_t>(buf->index * cam->span());
        buf->flags = V4L2_BUF_FLAG_MAPPED | (request == VIDIOC_QBUF ? V4L2_BUF_FLAG_QUEUED : 0);
        return done(0, 0);
      }
      if (!cam->streaming) return done(-1, EINVAL);
      if (cam->stalled || cam->queued.empty()) return done(-1, EAGAIN);
      const uint32_t index = cam->queued.front();
      cam->queued.pop_front();
      ++cam->dequeued;
      if (cam->skip_sequence_every > 0 && cam->dequeued % cam->skip_sequence_every == 0) ++cam->sequence;
      const uint32_t seq = cam->sequence++;
      const std::vector<uint8_t> frame = cam->render(seq);
      const int fd = ::open(cam->node_path.c_str(), O_WRONLY);
      if (fd < 0) return done(-1, EIO);
      const ssize_t written = pwrite(fd, frame.data(), frame.size(), static_cast<off_t>(index) * cam->span());
      ::close(fd);
      if (written != static_cast<ssize_t>(frame.size())) return done(-1, EIO);
      buf->index = index;
      buf->bytesused = static_cast<uint32_t>(frame.size());
      buf->length = cam->pix.sizeimage;
      buf->m.offset = static_cast<uint32_t>(index * cam->span());
      buf->sequence = seq;
      buf->field = V4L2_FIELD_NONE;
      buf->flags = V4L2_BUF_FLAG_MAPPED | V4L2_BUF_FLAG_DONE | V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
      if (cam->error_every > 0 && cam->dequeued % cam->error_every == 0) buf->flags |= V4L2_BUF_FLAG_ERROR;
      timespec now{};
      clock_gettime(CLOCK_MONOTONIC, &now);
      buf->timestamp.tv_sec = now.tv_sec;
      buf->timestamp.tv_usec = now.tv_nsec / 1000;
      return done(0, 0);
    }
    case VIDIOC_STREAMON:
    case VIDIOC_STREAMOFF: {
      cam->streaming = request == VIDIOC_STREAMON;
      if (!cam->streaming) cam->queued.clear();
      return done(0, 0);
    }
    default:
      return FALSE;  // umockdev's default answer
  }
}

class V4l2Umockdev : public ::testing::Test {
 protected:
  void SetUp() override {
    testbed_ = umockdev_testbed_new();
    if (!umockdev_in_mock_environment()) GTEST_SKIP() << "not under umockdev-wrapper (ctest runs this suite as capture_v4l2_umockdev)";
    GError* error = nullptr;
    const char* description =
        "P: /devices/virtual/video4linux/video0\n"
        "N: video0=00\n"
        "E: DEVNAME=/dev/video0\n"
        "E: SUBSYSTEM=video4linux\n"
        "E: MAJOR=81\n"
        "E: MINOR=0\n"
        "A: dev=81:0\\n\n"
        "A: name=fro test camera\\n\n";
    ASSERT_TRUE(umockdev_testbed_add_from_string(testbed_, description, &error)) << (error ? error->message : "");
    gchar* root = umockdev_testbed_get_root_dir(testbed_);
    camera_.node_path = std::string(root) + "/dev/video0";
    g_free(root);
    camera_.pix.pixelformat = V4L2_PIX_FMT_YUYV;
    camera_.pix.width = 320;
    camera_.pix.height = 240;
    camera_.negotiate(camera_.pix);
    handler_ = umockdev_ioctl_base_new();
    g_signal_connect(handler_, "handle-ioctl", G_CALLBACK(handle_ioctl), &camera_);
    ASSERT_TRUE(umockdev_testbed_attach_ioctl(testbed_, "/dev/video0", handler_, &error)) << (error ? error->message : "");
  }
  void TearDown() override {
    if (handler_ != nullptr) {
      umockdev_testbed_detach_ioctl(testbed_, "/dev/video0", nullptr);
      g_object_unref(handler_);
    }
    if (testbed_ != nullptr) g_object_unref(testbed_);
  }

  std::unique_ptr<Camera> open() {
    auto cam = open_v4l2_camera("/dev/video0");
    EXPECT_TRUE(cam.ok()) << cam.status().to_string();
    return cam.ok() ? std::move(cam).value() : nullptr;
  }

  UMockdevTestbed* testbed_ = nullptr;
  UMockdevIoctlBase* handler_ = nullptr;
  EmulatedCamera camera_;
};

TEST_F(V4l2Umockdev, ReportsTheDeviceAndItsNegotiatedFormat) {
  auto cam = open();
  ASSERT_TRUE(cam);
  const CameraInfo info = cam->info();
  EXPECT_EQ(info.model, "fro test camera");
  EXPECT_EQ(info.vendor, "fro-emulated");
  EXPECT_EQ(info.available_formats, (std::vector<std::string>{"YUYV", "MJPG", "GREY"}));
  EXPECT_EQ(info.device_format, "YUYV");
  EXPECT_EQ(info.pixel_format, PixelFormat::kYuyv);
  EXPECT_EQ(info.width, 320);
  EXPECT_EQ(info.bytes_per_line, 640);
  EXPECT_DOUBLE_EQ(info.frame_rate_hz, 30.0);
}

TEST_F(V4l2Umockdev, YuyvFramesDecodeToTheRenderedLuma) {
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kYuyv;
  s.region = cv::Rect(0, 0, 160, 120);
  s.buffer_count = 4;
  Status configured = cam->configure(s);
  ASSERT_TRUE(configured.ok()) << configured.to_string();
  {
    Status started = cam->start();
    ASSERT_TRUE(started.ok()) << started.to_string();
  }
  EXPECT_EQ(cam->info().buffer_count, 4);
  for (int i = 0; i < 6; ++i) {  // more frames than buffers: requeueing works
    auto f = cam->grab(milliseconds(2000));
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    ASSERT_EQ(f->image.type(), CV_8UC3);
    ASSERT_EQ(f->image.size(), cv::Size(160, 120));
    EXPECT_EQ(f->frame_id, static_cast<uint64_t>(i));
    int bad = 0;
    for (int y = 0; y < 120; ++y)
      for (int x = 0; x < 160; ++x) {
        const cv::Vec3b p = f->image.at<cv::Vec3b>(y, x);
        const double expected = (luma_value(x, y, static_cast<uint32_t>(i)) - 16) * 255.0 / 219.0;
        if (std::abs(p[1] - expected) > 2.5 || p[0] != p[1] || p[1] != p[2]) ++bad;
      }
    EXPECT_EQ(bad, 0) << "frame " << i;
  }
  ASSERT_TRUE(cam->stop().ok());
  EXPECT_EQ(cam->stats().frames, 6u);
  EXPECT_EQ(cam->stats().dropped, 0u);
}

TEST_F(V4l2Umockdev, GreyFramesHonourThePaddedStride) {
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 100, 50);
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->info().bytes_per_line, 100 + static_cast<int>(kGreyPadding));
  {
    Status started = cam->start();
    ASSERT_TRUE(started.ok()) << started.to_string();
  }
  auto f = cam->grab(milliseconds(2000));
  ASSERT_TRUE(f.ok()) << f.status().to_string();
  ASSERT_EQ(f->image.type(), CV_8UC1);
  int bad = 0;
  for (int y = 0; y < 50; ++y)
    for (int x = 0; x < 100; ++x) bad += f->image.at<uint8_t>(y, x) != grey_value(x, y, static_cast<uint32_t>(f->frame_id));
  EXPECT_EQ(bad, 0);
}

TEST_F(V4l2Umockdev, MjpegFramesDecode) {
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMjpeg;
  s.region = cv::Rect(0, 0, 64, 48);
  ASSERT_TRUE(cam->configure(s).ok());
  EXPECT_EQ(cam->info().device_format, "MJPG");
  {
    Status started = cam->start();
    ASSERT_TRUE(started.ok()) << started.to_string();
  }
  for (int i = 0; i < 3; ++i) {
    auto f = cam->grab(milliseconds(2000));
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    const int level = mjpeg_level(static_cast<uint32_t>(f->frame_id));
    const cv::Scalar mean = cv::mean(f->image);
    EXPECT_NEAR(mean[0], level, 4);
    EXPECT_NEAR(mean[2], 255 - level, 4);
  }
}

TEST_F(V4l2Umockdev, DroppedAndErroredFramesAreCountedAndNotDelivered) {
  {
    std::lock_guard<std::mutex> lock(camera_.mutex);
    camera_.skip_sequence_every = 3;
    camera_.error_every = 4;
  }
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono8;
  s.region = cv::Rect(0, 0, 32, 16);
  ASSERT_TRUE(cam->configure(s).ok());
  {
    Status started = cam->start();
    ASSERT_TRUE(started.ok()) << started.to_string();
  }
  for (int i = 0; i < 9; ++i) {
    auto f = cam->grab(milliseconds(2000));
    ASSERT_TRUE(f.ok()) << f.status().to_string();
    int bad = 0;
    for (int y = 0; y < 16; ++y)
      for (int x = 0; x < 32; ++x) bad += f->image.at<uint8_t>(y, x) != grey_value(x, y, static_cast<uint32_t>(f->frame_id));
    EXPECT_EQ(bad, 0);
  }
  const CaptureStats st = cam->stats();
  EXPECT_EQ(st.frames, 9u);
  // 9 good frames + the errored ones: dequeues 1..11 with errors at 4 and 8, skips at 3, 6, 9.
  EXPECT_EQ(st.incomplete, 2u);
  EXPECT_EQ(st.dropped, 3u);
}

TEST_F(V4l2Umockdev, AStalledDeviceTimesOutOnTime) {
  {
    std::lock_guard<std::mutex> lock(camera_.mutex);
    camera_.stalled = true;
  }
  auto cam = open();
  ASSERT_TRUE(cam);
  {
    Status started = cam->start();
    ASSERT_TRUE(started.ok()) << started.to_string();
  }
  const auto t0 = std::chrono::steady_clock::now();
  auto f = cam->grab(milliseconds(200));
  const auto waited = std::chrono::steady_clock::now() - t0;
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), ErrorCode::kTimeout);
  EXPECT_GE(waited, milliseconds(190));
  EXPECT_LT(waited, milliseconds(3000));
  EXPECT_EQ(cam->stats().timeouts, 1u);
  ASSERT_TRUE(cam->stop().ok());
}

TEST_F(V4l2Umockdev, WhatTheDriverCannotDoIsAnError) {
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.pixel_format = PixelFormat::kMono16;  // Y16 is not offered
  Status st = cam->configure(s);
  EXPECT_EQ(st.code(), ErrorCode::kUnsupported);
  EXPECT_NE(st.message().find("YUYV, MJPG, GREY"), std::string::npos) << st.message();
  s = {};
  s.region = cv::Rect(0, 0, 1000, 1000);
  st = cam->configure(s);
  EXPECT_EQ(st.code(), ErrorCode::kUnsupported);
  EXPECT_NE(st.message().find("640x480"), std::string::npos) << st.message();
  s = {};
  s.trigger = TriggerMode::kSoftware;
  EXPECT_EQ(cam->configure(s).code(), ErrorCode::kUnsupported);
  s = {};
  s.gain_db = 3;
  EXPECT_EQ(cam->configure(s).code(), ErrorCode::kUnsupported);
  s = {};
  s.exposure_us = 5e6;  // the control stops at 10000 x 100 us = 1 s
  EXPECT_EQ(cam->configure(s).code(), ErrorCode::kOutOfRange);
  EXPECT_EQ(cam->grab(milliseconds(10)).status().code(), ErrorCode::kFailedPrecondition);
}

TEST_F(V4l2Umockdev, ExposureAndFrameRateReachTheDriver) {
  auto cam = open();
  ASSERT_TRUE(cam);
  CameraSettings s;
  s.exposure_us = 2500;
  s.frame_rate_hz = 60;
  Status st = cam->configure(s);
  ASSERT_TRUE(st.ok()) << st.to_string();
  {
    std::lock_guard<std::mutex> lock(camera_.mutex);  // the handler wrote it on umockdev's thread
    EXPECT_EQ(camera_.exposure_100us, 25);
  }
  EXPECT_DOUBLE_EQ(cam->info().exposure_us, 2500);
  EXPECT_DOUBLE_EQ(cam->info().frame_rate_hz, 60);
}

}  // namespace
}  // namespace fro::capture
