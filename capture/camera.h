// The camera interface every capture backend implements (libcamera-style: small, one folder per
// backend). Backends: capture/aravis/ (GigE/USB3 Vision), capture/v4l2/ (raw ioctls), and the
// simulated camera, which sim/ implements and registers (capture/ never includes sim/).
//
// Feature names follow GenICam SFNC: ExposureTime (us), Gain (dB), PixelFormat, TriggerMode,
// TriggerSource. A setting a backend cannot honour is an Unsupported status, never ignored.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::capture {

enum class PixelFormat { kMono8, kMono16, kRgb8, kBayerRG8, kBayerGR8, kBayerGB8, kBayerBG8, kYuyv, kMjpeg };
std::string_view pixel_format_name(PixelFormat f);  // SFNC names: "Mono8", "BayerRG8", "YUYV", "MJPEG"
Result<PixelFormat> parse_pixel_format(std::string_view name);
// Bits per sample of the decoded image: 16 for Mono16, 8 for the rest.
int pixel_format_bits(PixelFormat f);

enum class TriggerMode { kFreeRun, kSoftware, kHardware };
std::string_view trigger_mode_name(TriggerMode mode);  // "free_run", "software", "hardware"
Result<TriggerMode> parse_trigger_mode(std::string_view name);

struct CameraSettings {
  std::optional<double> exposure_us;      // ExposureTime
  std::optional<double> gain_db;          // Gain
  std::optional<PixelFormat> pixel_format;
  std::optional<cv::Rect> region;         // OffsetX/OffsetY/Width/Height
  TriggerMode trigger = TriggerMode::kFreeRun;
  std::string trigger_source = "Software";  // or "Line0" for a hardware trigger
  std::optional<double> focus_d;          // lens focus in diopters, where the lens is motorised (sim)
  int buffer_count = 8;                   // stream buffer pool
  std::optional<double> frame_rate_hz;    // AcquisitionFrameRate (free run); V4L2: the frame interval
};

// Checks the settings before any device is touched: finite positive exposure, finite gain, a region
// with positive size and non-negative offsets, 1..64 buffers, a trigger source for a hardware trigger.
Status validate(const CameraSettings& settings);

// What the backend actually negotiated, which may differ from what was asked.
struct CameraInfo {
  std::string uri;
  std::string model;
  int width = 0, height = 0;
  PixelFormat pixel_format = PixelFormat::kMono8;
  double exposure_us = 0, gain_db = 0;
  int bits_per_sample = 8;
  // Added for the hardware backends (compatible extensions).
  std::string vendor;
  std::string serial;
  int offset_x = 0, offset_y = 0;
  TriggerMode trigger = TriggerMode::kFreeRun;
  std::string trigger_source;             // as negotiated ("Software", "Line0"; empty in free run)
  int buffer_count = 0;                   // buffers in the stream pool
  double frame_rate_hz = 0;               // the device's nominal rate, 0 where unknown
  std::string device_format;              // the device's own name for the format: "Mono8", V4L2 fourcc "YUYV"
  int bytes_per_line = 0;                 // of the raw device buffer, where the device reports it
  size_t payload_bytes = 0;               // of one raw frame as the device sends it
  std::vector<std::string> available_formats;  // every format the device offers, in its own names
};

struct Frame {
  // CV_8UC1 or CV_16UC1 for mono, CV_8UC3 (BGR) for colour; Bayer is demosaiced, YUYV/MJPEG decoded.
  cv::Mat image;
  int64_t timestamp_ns = 0;  // device timestamp where the device has one, else host CLOCK_MONOTONIC
  uint64_t frame_id = 0;
  PixelFormat source_format = PixelFormat::kMono8;
};

struct CaptureStats {
  uint64_t frames = 0;      // delivered complete
  uint64_t dropped = 0;     // lost (frame-id gaps, buffer underruns)
  uint64_t incomplete = 0;  // arrived with missing packets; not delivered
  uint64_t timeouts = 0;
  // Added for the hardware backends (compatible extensions).
  uint64_t underruns = 0;        // Aravis: arrivals that found no free buffer (GigE counts each packet of the lost frame)
  uint64_t missing_packets = 0;  // GigE Vision packets never received (after resends)
  uint64_t resent_packets = 0;   // GigE Vision packets recovered by resend requests
};

class Camera {
 public:
  virtual ~Camera() = default;
  virtual Status configure(const CameraSettings& settings) = 0;
  virtual CameraInfo info() const = 0;
  virtual Status start() = 0;
  // Fires the software trigger (TriggerMode kSoftware); Unsupported elsewhere.
  virtual Status trigger() = 0;
  // Waits at most `timeout` for the next complete frame; Timeout status after it. Never hangs.
  virtual Result<Frame> grab(std::chrono::milliseconds timeout) = 0;
  virtual Status stop() = 0;
  virtual CaptureStats stats() const = 0;
};

// Opens cameras by URI: the part before the first ':' picks the backend ("aravis:127.0.0.1",
// "v4l2:/dev/video0", "sim:"); the rest goes to its factory.
class CameraRegistry {
 public:
  using Factory = std::function<Result<std::unique_ptr<Camera>>(const std::string& rest)>;
  void add(const std::string& scheme, Factory factory);
  Result<std::unique_ptr<Camera>> open(const std::string& uri) const;
  std::vector<std::string> schemes() const;

 private:
  std::map<std::string, Factory> factories_;
};

// Adds the hardware backends of this folder (aravis, v4l2). sim/ adds "sim".
void add_hardware_backends(CameraRegistry& registry);

}  // namespace fro::capture
