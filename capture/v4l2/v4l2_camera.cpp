#include "capture/v4l2/v4l2_camera.h"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <optional>
#include <thread>
#include <vector>

#include "capture/pixel_decode.h"

namespace fro::capture {
namespace {

using Clock = std::chrono::steady_clock;

struct FourccFormat {
  PixelFormat format;
  uint32_t fourcc;
};
constexpr FourccFormat kFourccs[] = {
    {PixelFormat::kYuyv, V4L2_PIX_FMT_YUYV},       {PixelFormat::kMjpeg, V4L2_PIX_FMT_MJPEG},
    {PixelFormat::kMono8, V4L2_PIX_FMT_GREY},      {PixelFormat::kMono16, V4L2_PIX_FMT_Y16},
    {PixelFormat::kRgb8, V4L2_PIX_FMT_RGB24},      {PixelFormat::kBayerRG8, V4L2_PIX_FMT_SRGGB8},
    {PixelFormat::kBayerGR8, V4L2_PIX_FMT_SGRBG8}, {PixelFormat::kBayerGB8, V4L2_PIX_FMT_SGBRG8},
    {PixelFormat::kBayerBG8, V4L2_PIX_FMT_SBGGR8},
};

std::optional<PixelFormat> format_of(uint32_t fourcc) {
  for (const auto& f : kFourccs)
    if (f.fourcc == fourcc) return f.format;
  if (fourcc == V4L2_PIX_FMT_JPEG) return PixelFormat::kMjpeg;  // some UVC drivers name MJPEG so
  return std::nullopt;
}

uint32_t fourcc_of(PixelFormat format) {
  for (const auto& f : kFourccs)
    if (f.format == format) return f.fourcc;
  return 0;
}

int xioctl(int fd, unsigned long request, void* arg) {
  int r;
  do r = ::ioctl(fd, request, arg);
  while (r == -1 && errno == EINTR);
  return r;
}

int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}

struct MappedBuffer {
  void* start = MAP_FAILED;
  size_t length = 0;
};

class V4l2Camera final : public Camera {
 public:
  V4l2Camera(int fd, std::string path) : fd_(fd), path_(std::move(path)) {}
  ~V4l2Camera() override {
    (void)stop();
    ::close(fd_);
  }

  Status init() {
    v4l2_capability cap{};
    if (xioctl(fd_, VIDIOC_QUERYCAP, &cap) == -1) return ErrnoError("VIDIOC_QUERYCAP", path_, errno);
    const uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE))
      return Unsupported(where("not a single-planar video capture device (capabilities 0x" + hex(caps) + ")"));
    if (!(caps & V4L2_CAP_STREAMING)) return Unsupported(where("the device does not support mmap streaming"));
    info_.uri = "v4l2:" + path_;
    info_.model = reinterpret_cast<const char*>(cap.card);
    info_.vendor = reinterpret_cast<const char*>(cap.driver);
    info_.serial = reinterpret_cast<const char*>(cap.bus_info);
    for (uint32_t index = 0;; ++index) {
      v4l2_fmtdesc desc{};
      desc.index = index;
      desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      if (xioctl(fd_, VIDIOC_ENUM_FMT, &desc) == -1) break;  // EINVAL ends the list
      info_.available_formats.push_back(fourcc_name(desc.pixelformat));
      offered_.push_back(desc.pixelformat);
      if (index > 256) break;  // a device that never ends its list
    }
    if (offered_.empty()) return DeviceError(where("VIDIOC_ENUM_FMT lists no formats"));
    FRO_RETURN_IF_ERROR(read_format());
    if (!format_of(current_.pixelformat)) {
      // Start from a format this backend decodes, preferring YUYV, the one every UVC camera has.
      for (PixelFormat preferred : {PixelFormat::kYuyv, PixelFormat::kMjpeg, PixelFormat::kMono8}) {
        if (std::find(offered_.begin(), offered_.end(), fourcc_of(preferred)) == offered_.end()) continue;
        FRO_RETURN_IF_ERROR(set_format(fourcc_of(preferred), current_.width, current_.height));
        break;
      }
    }
    return Status::Ok();
  }

  Status configure(const CameraSettings& s) override {
    FRO_RETURN_IF_ERROR(validate(s));
    if (streaming_ || !buffers_.empty()) return FailedPrecondition(where("configure while streaming: call stop() first"));
    if (s.trigger != TriggerMode::kFreeRun)
      return Unsupported(where("V4L2 cameras run free: " + std::string(trigger_mode_name(s.trigger)) + " trigger unsupported"));
    if (s.gain_db) return Unsupported(where("Gain in dB: V4L2_CID_GAIN has device-specific units"));
    if (s.focus_d) return Unsupported(where("focus_d: no diopter-calibrated focus control"));
    if (s.region && (s.region->x != 0 || s.region->y != 0))
      return Unsupported(where("region offsets: V4L2 capture sets only the frame size"));

    uint32_t fourcc = current_.pixelformat;
    if (s.pixel_format) {
      fourcc = fourcc_of(*s.pixel_format);
      if (std::find(offered_.begin(), offered_.end(), fourcc) == offered_.end())
        return Unsupported(where("PixelFormat " + std::string(pixel_format_name(*s.pixel_format)) + " (" + fourcc_name(fourcc) +
                                 "): the device offers " + join(info_.available_formats)));
    }
    const uint32_t width = s.region ? static_cast<uint32_t>(s.region->width) : current_.width;
    const uint32_t height = s.region ? static_cast<uint32_t>(s.region->height) : current_.height;
    FRO_RETURN_IF_ERROR(set_format(fourcc, width, height));
    if (current_.pixelformat != fourcc)
      return Unsupported(where("asked for " + fourcc_name(fourcc) + ", the driver negotiated " + fourcc_name(current_.pixelformat)));
    if (s.region && (current_.width != width || current_.height != height))
      return Unsupported(where("asked for " + std::to_string(width) + "x" + std::to_string(height) + ", the driver negotiated " +
                               std::to_string(current_.width) + "x" + std::to_string(current_.height)));
    if (s.exposure_us) FRO_RETURN_IF_ERROR(set_exposure(*s.exposure_us));
    if (s.frame_rate_hz) FRO_RETURN_IF_ERROR(set_frame_rate(*s.frame_rate_hz));
    buffer_count_ = s.buffer_count;
    info_.buffer_count = buffer_count_;
    return Status::Ok();
  }

  CameraInfo info() const override { return info_; }

  Status start() override {
    if (streaming_) return FailedPrecondition(where("start: already streaming"));
    if (!format_of(current_.pixelformat))
      return Unsupported(where("format " + fourcc_name(current_.pixelformat) + " is not one this backend decodes"));
    v4l2_requestbuffers req{};
    req.count = static_cast<uint32_t>(buffer_count_);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (xioctl(fd_, VIDIOC_REQBUFS, &req) == -1) return ErrnoError("VIDIOC_REQBUFS", path_, errno);
    if (req.count < 1) return ResourceExhausted(where("the driver granted no capture buffers"));
    for (uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer buf{};
      buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      buf.memory = V4L2_MEMORY_MMAP;
      buf.index = i;
      if (xioctl(fd_, VIDIOC_QUERYBUF, &buf) == -1) return fail_start(ErrnoError("VIDIOC_QUERYBUF", path_, errno));
      MappedBuffer mapped;
      mapped.length = buf.length;
      mapped.start = ::mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, buf.m.offset);
      if (mapped.start == MAP_FAILED) return fail_start(ErrnoError("mmap of capture buffer " + std::to_string(i), path_, errno));
      buffers_.push_back(mapped);
    }
    for (uint32_t i = 0; i < buffers_.size(); ++i) FRO_RETURN_IF_ERROR(fail_start(queue(i)));
    v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_STREAMON, &type) == -1) return fail_start(ErrnoError("VIDIOC_STREAMON", path_, errno));
    streaming_ = true;
    stats_ = {};
    last_sequence_.reset();
    info_.buffer_count = static_cast<int>(buffers_.size());
    return Status::Ok();
  }

  Status trigger() override { return Unsupported(where("V4L2 cameras have no software trigger")); }

  Result<Frame> grab(std::chrono::milliseconds timeout) override {
    if (!streaming_) return FailedPrecondition(where("grab(): not started"));
    if (timeout.count() < 0) return InvalidArgument(where("grab(): timeout " + std::to_string(timeout.count()) + " ms is negative"));
    const auto deadline = Clock::now() + timeout;
    bool poll_said_ready = false;
    for (;;) {
      v4l2_buffer buf{};
      buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      buf.memory = V4L2_MEMORY_MMAP;
      if (xioctl(fd_, VIDIOC_DQBUF, &buf) == 0) {
        Result<Frame> frame = take(buf);
        FRO_RETURN_IF_ERROR(queue(buf.index));
        if (frame.ok()) return frame;
        if (frame.status().code() != ErrorCode::kCancelled) return frame.status();
        continue;  // incomplete: counted, keep waiting
      }
      const int err = errno;
      if (err == ENODEV) return Disconnected(where("the device went away (VIDIOC_DQBUF: ENODEV)"));
      if (err == EIO) {  // a buffer the driver could not fill; it stays queued
        ++stats_.incomplete;
        continue;
      }
      if (err != EAGAIN) return ErrnoError("VIDIOC_DQBUF", path_, err);
      const auto now = Clock::now();
      if (now >= deadline) {
        ++stats_.timeouts;
        return Timeout(where("no frame within " + std::to_string(timeout.count()) + " ms"));
      }
      // poll() blocks on a real device; on an emulated node (a regular file) it returns at once,
      // so a second "ready" with nothing to dequeue sleeps briefly instead of spinning.
      if (poll_said_ready) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - now).count();
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, static_cast<int>(std::clamp<int64_t>(left, 1, 50)));
      if (r < 0 && errno != EINTR) return ErrnoError("poll", path_, errno);
      if (r > 0 && (p.revents & (POLLERR | POLLHUP | POLLNVAL)) && !(p.revents & POLLIN))
        return Disconnected(where("poll reports the device gone"));
      poll_said_ready = r > 0;
    }
  }

  Status stop() override {
    Status status = Status::Ok();
    if (streaming_) {
      v4l2_buf_type type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      if (xioctl(fd_, VIDIOC_STREAMOFF, &type) == -1 && errno != ENODEV) status = ErrnoError("VIDIOC_STREAMOFF", path_, errno);
      streaming_ = false;
    }
    release_buffers();
    return status;
  }

  CaptureStats stats() const override { return stats_; }

 private:
  static std::string hex(uint32_t v) {
    char s[16];
    std::snprintf(s, sizeof s, "%x", v);
    return s;
  }
  static std::string join(const std::vector<std::string>& items) {
    std::string out;
    for (const auto& s : items) out += (out.empty() ? "" : ", ") + s;
    return out;
  }
  std::string where(const std::string& what) const { return "v4l2:" + path_ + ": " + what; }

  Status fail_start(Status status) {
    if (!status.ok()) release_buffers();
    return status;
  }

  void release_buffers() {
    for (auto& b : buffers_)
      if (b.start != MAP_FAILED) ::munmap(b.start, b.length);
    const bool had = !buffers_.empty();
    buffers_.clear();
    if (had) {
      v4l2_requestbuffers req{};
      req.count = 0;
      req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      req.memory = V4L2_MEMORY_MMAP;
      (void)xioctl(fd_, VIDIOC_REQBUFS, &req);  // frees the driver's buffers; failure leaves nothing to undo
    }
  }

  Status queue(uint32_t index) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = index;
    if (xioctl(fd_, VIDIOC_QBUF, &buf) == -1) return ErrnoError("VIDIOC_QBUF", path_, errno);
    return Status::Ok();
  }

  Status read_format() {
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_FMT, &fmt) == -1) return ErrnoError("VIDIOC_G_FMT", path_, errno);
    current_ = fmt.fmt.pix;
    update_info();
    return Status::Ok();
  }

  Status set_format(uint32_t fourcc, uint32_t width, uint32_t height) {
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.pixelformat = fourcc;
    fmt.fmt.pix.width = width;
    fmt.fmt.pix.height = height;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (xioctl(fd_, VIDIOC_S_FMT, &fmt) == -1) return ErrnoError("VIDIOC_S_FMT " + fourcc_name(fourcc), path_, errno);
    return read_format();  // what the driver settled on, which may differ from what was asked
  }

  void update_info() {
    info_.width = static_cast<int>(current_.width);
    info_.height = static_cast<int>(current_.height);
    info_.device_format = fourcc_name(current_.pixelformat);
    info_.bytes_per_line = static_cast<int>(current_.bytesperline);
    info_.payload_bytes = current_.sizeimage;
    if (auto f = format_of(current_.pixelformat)) {
      info_.pixel_format = *f;
      info_.bits_per_sample = pixel_format_bits(*f);
    }
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_PARM, &parm) == 0 && parm.parm.capture.timeperframe.numerator != 0)
      info_.frame_rate_hz = static_cast<double>(parm.parm.capture.timeperframe.denominator) /
                            parm.parm.capture.timeperframe.numerator;
  }

  Status set_frame_rate(double hz) {
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_PARM, &parm) == -1 || !(parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME))
      return Unsupported(where("the device does not set its frame interval (V4L2_CAP_TIMEPERFRAME)"));
    parm.parm.capture.timeperframe.numerator = 1000;
    parm.parm.capture.timeperframe.denominator = static_cast<uint32_t>(std::llround(hz * 1000.0));
    if (xioctl(fd_, VIDIOC_S_PARM, &parm) == -1) return ErrnoError("VIDIOC_S_PARM", path_, errno);
    update_info();  // the driver rounds to an interval it has
    return Status::Ok();
  }

  Status set_exposure(double exposure_us) {
    v4l2_queryctrl q{};
    q.id = V4L2_CID_EXPOSURE_ABSOLUTE;
    if (xioctl(fd_, VIDIOC_QUERYCTRL, &q) == -1 || (q.flags & V4L2_CTRL_FLAG_DISABLED))
      return Unsupported(where("ExposureTime: the device has no V4L2_CID_EXPOSURE_ABSOLUTE control"));
    const auto units = static_cast<int64_t>(std::llround(exposure_us / 100.0));  // the control counts 100 us
    if (units < q.minimum || units > q.maximum)
      return OutOfRange(where("ExposureTime " + std::to_string(exposure_us) + " us is outside [" +
                              std::to_string(q.minimum * 100) + ", " + std::to_string(q.maximum * 100) + "] us"));
    v4l2_control manual{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
    (void)xioctl(fd_, VIDIOC_S_CTRL, &manual);  // absent on cameras without auto exposure
    v4l2_control ctrl{V4L2_CID_EXPOSURE_ABSOLUTE, static_cast<int32_t>(units)};
    if (xioctl(fd_, VIDIOC_S_CTRL, &ctrl) == -1) return ErrnoError("VIDIOC_S_CTRL exposure_time_absolute", path_, errno);
    if (xioctl(fd_, VIDIOC_G_CTRL, &ctrl) == 0) info_.exposure_us = ctrl.value * 100.0;
    else info_.exposure_us = static_cast<double>(units) * 100.0;
    return Status::Ok();
  }

  Result<Frame> take(const v4l2_buffer& buf) {
    if (buf.index >= buffers_.size()) return ProtocolError(where("VIDIOC_DQBUF returned buffer index " + std::to_string(buf.index)));
    if (last_sequence_ && buf.sequence > *last_sequence_ + 1) stats_.dropped += buf.sequence - *last_sequence_ - 1;
    last_sequence_ = buf.sequence;
    if (buf.flags & V4L2_BUF_FLAG_ERROR) {
      ++stats_.incomplete;
      return Cancelled("incomplete");
    }
    const PixelFormat format = *format_of(current_.pixelformat);
    const auto* data = static_cast<const uint8_t*>(buffers_[buf.index].start);
    size_t bytes = buf.bytesused != 0 ? buf.bytesused : current_.sizeimage;
    bytes = std::min(bytes, buffers_[buf.index].length);
    Result<cv::Mat> image = decode_pixels(format, data, bytes, static_cast<int>(current_.width),
                                          static_cast<int>(current_.height), format == PixelFormat::kMjpeg ? 0 : current_.bytesperline);
    if (!image.ok()) {
      ++stats_.incomplete;
      return Cancelled("undecodable");
    }
    Frame frame;
    frame.image = std::move(image).value();
    frame.frame_id = buf.sequence;
    frame.source_format = format;
    const int64_t ts = static_cast<int64_t>(buf.timestamp.tv_sec) * 1000000000LL + static_cast<int64_t>(buf.timestamp.tv_usec) * 1000;
    frame.timestamp_ns = ts != 0 ? ts : monotonic_ns();
    ++stats_.frames;
    return frame;
  }

  int fd_;
  std::string path_;
  std::vector<uint32_t> offered_;
  v4l2_pix_format current_{};
  std::vector<MappedBuffer> buffers_;
  bool streaming_ = false;
  int buffer_count_ = CameraSettings{}.buffer_count;
  CameraInfo info_;
  CaptureStats stats_;
  std::optional<uint32_t> last_sequence_;
};

}  // namespace

std::string fourcc_name(uint32_t fourcc) {
  std::string out(4, '.');
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((fourcc >> (8 * i)) & 0xFF);
    if (c >= 0x20 && c < 0x7F) out[i] = c;
  }
  while (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

Result<std::unique_ptr<Camera>> open_v4l2_camera(const std::string& device_path) {
  if (device_path.empty()) return InvalidArgument("v4l2: no device path (expected v4l2:/dev/videoN)");
  const int fd = ::open(device_path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    if (err == ENOENT) return NotFound("v4l2:" + device_path + ": no such device");
    return ErrnoError("open", device_path, err);
  }
  auto camera = std::make_unique<V4l2Camera>(fd, device_path);
  FRO_RETURN_IF_ERROR(camera->init());
  return std::unique_ptr<Camera>(std::move(camera));
}

}  // namespace fro::capture
