// Names of pixel formats and trigger modes, and the up-front check of CameraSettings.
#include <array>
#include <cmath>
#include <utility>

#include "capture/camera.h"

namespace fro::capture {
namespace {

constexpr std::array<std::pair<PixelFormat, std::string_view>, 9> kFormatNames = {{
    {PixelFormat::kMono8, "Mono8"},
    {PixelFormat::kMono16, "Mono16"},
    {PixelFormat::kRgb8, "RGB8"},
    {PixelFormat::kBayerRG8, "BayerRG8"},
    {PixelFormat::kBayerGR8, "BayerGR8"},
    {PixelFormat::kBayerGB8, "BayerGB8"},
    {PixelFormat::kBayerBG8, "BayerBG8"},
    {PixelFormat::kYuyv, "YUYV"},
    {PixelFormat::kMjpeg, "MJPEG"},
}};

constexpr std::array<std::pair<TriggerMode, std::string_view>, 3> kTriggerNames = {{
    {TriggerMode::kFreeRun, "free_run"},
    {TriggerMode::kSoftware, "software"},
    {TriggerMode::kHardware, "hardware"},
}};

constexpr int kMaxBuffers = 64;

}  // namespace

std::string_view pixel_format_name(PixelFormat f) {
  for (const auto& [format, name] : kFormatNames)
    if (format == f) return name;
  return "unknown";
}

Result<PixelFormat> parse_pixel_format(std::string_view name) {
  for (const auto& [format, known] : kFormatNames)
    if (known == name) return format;
  std::string list;
  for (const auto& [format, known] : kFormatNames) list += (list.empty() ? "" : ", ") + std::string(known);
  return InvalidArgument("pixel format '" + std::string(name) + "' is not one of " + list);
}

int pixel_format_bits(PixelFormat f) { return f == PixelFormat::kMono16 ? 16 : 8; }

std::string_view trigger_mode_name(TriggerMode mode) {
  for (const auto& [m, name] : kTriggerNames)
    if (m == mode) return name;
  return "unknown";
}

Result<TriggerMode> parse_trigger_mode(std::string_view name) {
  for (const auto& [mode, known] : kTriggerNames)
    if (known == name) return mode;
  return InvalidArgument("trigger mode '" + std::string(name) + "' is not one of free_run, software, hardware");
}

Status validate(const CameraSettings& s) {
  if (s.exposure_us && !(std::isfinite(*s.exposure_us) && *s.exposure_us > 0))
    return InvalidArgument("ExposureTime must be a finite number of microseconds > 0, got " + std::to_string(*s.exposure_us));
  if (s.gain_db && !std::isfinite(*s.gain_db)) return InvalidArgument("Gain must be a finite number of dB");
  if (s.region) {
    const cv::Rect& r = *s.region;
    if (r.width <= 0 || r.height <= 0 || r.x < 0 || r.y < 0)
      return InvalidArgument("region must have offsets >= 0 and a positive size, got " + std::to_string(r.width) + "x" +
                             std::to_string(r.height) + "+" + std::to_string(r.x) + "+" + std::to_string(r.y));
  }
  if (s.buffer_count < 1 || s.buffer_count > kMaxBuffers)
    return InvalidArgument("buffer_count must be in 1.." + std::to_string(kMaxBuffers) + ", got " + std::to_string(s.buffer_count));
  if (s.trigger == TriggerMode::kHardware && (s.trigger_source.empty() || s.trigger_source == "Software"))
    return InvalidArgument("a hardware trigger needs a line as trigger_source (e.g. \"Line0\"), got '" + s.trigger_source + "'");
  if (s.frame_rate_hz && !(std::isfinite(*s.frame_rate_hz) && *s.frame_rate_hz > 0))
    return InvalidArgument("frame_rate_hz must be finite and > 0, got " + std::to_string(*s.frame_rate_hz));
  if (s.focus_d && !std::isfinite(*s.focus_d)) return InvalidArgument("focus_d must be finite");
  return Status::Ok();
}

}  // namespace fro::capture
