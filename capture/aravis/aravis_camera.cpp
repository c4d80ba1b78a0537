#include "capture/aravis/aravis_camera.h"

#include <arv.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <mutex>
#include <string_view>
#include <vector>

#include "capture/pixel_decode.h"

namespace fro::capture {
namespace {

using Clock = std::chrono::steady_clock;

// Aravis's one process-wide set-up: the fake interface is off by default.
void enable_fake_interface() {
  static std::once_flag once;
  std::call_once(once, [] {
    arv_enable_interface("Fake");
    arv_update_device_list();
  });
}

// Takes ownership of a GError and turns it into a Status naming what was being done.
Status from_gerror(GError* error, std::string_view what, ErrorCode code = ErrorCode::kDevice) {
  std::string message = std::string(what) + ": " + (error != nullptr && error->message ? error->message : "unknown error");
  if (error != nullptr) g_error_free(error);
  return Status(code, message);
}

struct ArvFormat {
  PixelFormat format;
  ArvPixelFormat arv;
};
constexpr ArvFormat kArvFormats[] = {
    {PixelFormat::kMono8, ARV_PIXEL_FORMAT_MONO_8},          {PixelFormat::kMono16, ARV_PIXEL_FORMAT_MONO_16},
    {PixelFormat::kRgb8, ARV_PIXEL_FORMAT_RGB_8_PACKED},     {PixelFormat::kBayerRG8, ARV_PIXEL_FORMAT_BAYER_RG_8},
    {PixelFormat::kBayerGR8, ARV_PIXEL_FORMAT_BAYER_GR_8},   {PixelFormat::kBayerGB8, ARV_PIXEL_FORMAT_BAYER_GB_8},
    {PixelFormat::kBayerBG8, ARV_PIXEL_FORMAT_BAYER_BG_8},
};

Result<PixelFormat> from_arv_format(ArvPixelFormat arv) {
  for (const auto& f : kArvFormats)
    if (f.arv == arv) return f.format;
  char hex[32];
  std::snprintf(hex, sizeof hex, "0x%08x", static_cast<unsigned>(arv));
  return Unsupported(std::string("Aravis pixel format ") + hex + " is not one this backend decodes (Mono8, Mono16, RGB8, Bayer*8)");
}

std::vector<std::string> dup_strings(const char** list, guint n) {
  std::vector<std::string> out;
  if (list == nullptr) return out;
  for (guint i = 0; i < n; ++i) out.emplace_back(list[i]);
  g_free(list);
  return out;
}

std::string join(const std::vector<std::string>& items) {
  std::string out;
  for (const auto& s : items) out += (out.empty() ? "" : ", ") + s;
  return out;
}

class AravisCamera final : public Camera {
 public:
  AravisCamera(ArvCamera* camera, std::string id) : camera_(camera), id_(std::move(id)) {
    ArvDevice* device = arv_camera_get_device(camera_);
    if (device != nullptr)
      control_lost_handler_ = g_signal_connect(device, "control-lost", G_CALLBACK(&AravisCamera::on_control_lost), this);
  }

  ~AravisCamera() override {
    (void)stop();
    ArvDevice* device = arv_camera_get_device(camera_);
    if (device != nullptr && control_lost_handler_ != 0) g_signal_handler_disconnect(device, control_lost_handler_);
    g_object_unref(camera_);
  }

  Status init() {
    GError* error = nullptr;
    const char* model = arv_camera_get_model_name(camera_, &error);
    if (error != nullptr) return from_gerror(error, where("reading DeviceModelName"), ErrorCode::kDisconnected);
    info_.model = model ? model : "";
    const char* vendor = arv_camera_get_vendor_name(camera_, nullptr);
    info_.vendor = vendor ? vendor : "";
    const char* serial = arv_camera_get_device_serial_number(camera_, nullptr);
    info_.serial = serial ? serial : "";
    guint n = 0;
    const char** formats = arv_camera_dup_available_pixel_formats_as_strings(camera_, &n, nullptr);
    info_.available_formats = dup_strings(formats, n);
    return refresh_info();
  }

  Status configure(const CameraSettings& s) override {
    FRO_RETURN_IF_ERROR(validate(s));
    if (stream_ != nullptr) return FailedPrecondition(where("configure while streaming: call stop() first"));
    if (s.focus_d) return Unsupported(where("focus_d: this camera has no motorised focus"));
    GError* error = nullptr;

    if (s.pixel_format) {
      const std::string name(pixel_format_name(*s.pixel_format));
      if (std::find(info_.available_formats.begin(), info_.available_formats.end(), name) == info_.available_formats.end())
        return Unsupported(where("PixelFormat " + name + ": the camera offers " + join(info_.available_formats)));
      if (!from_arv_format_name_ok(*s.pixel_format))
        return Unsupported(where("PixelFormat " + name + ": not decoded by the Aravis backend"));
      arv_camera_set_pixel_format_from_string(camera_, name.c_str(), &error);
      if (error != nullptr) return from_gerror(error, where("setting PixelFormat " + name));
    }

    if (s.region) {
      const cv::Rect r = *s.region;
      gint sensor_w = 0, sensor_h = 0;
      arv_camera_get_sensor_size(camera_, &sensor_w, &sensor_h, &error);
      if (error != nullptr) return from_gerror(error, where("reading the sensor size"));
      if (r.x + r.width > sensor_w || r.y + r.height > sensor_h)
        return OutOfRange(where("region " + std::to_string(r.width) + "x" + std::to_string(r.height) + "+" +
                                std::to_string(r.x) + "+" + std::to_string(r.y) + " leaves the " + std::to_string(sensor_w) +
                                "x" + std::to_string(sensor_h) + " sensor"));
      // Width/Height first at offset 0 so a large region never meets an old offset out of bounds.
      arv_camera_set_region(camera_, 0, 0, r.width, r.height, &error);
      if (error == nullptr) arv_camera_set_region(camera_, r.x, r.y, r.width, r.height, &error);
      if (error != nullptr) return from_gerror(error, where("setting the region"), ErrorCode::kInvalidArgument);
    }

    if (s.exposure_us) {
      double lo = 0, hi = 0;
      arv_camera_get_exposure_time_bounds(camera_, &lo, &hi, &error);
      if (error != nullptr) return from_gerror(error, where("ExposureTime is not available"), ErrorCode::kUnsupported);
      if (*s.exposure_us < lo || *s.exposure_us > hi)
        return OutOfRange(where("ExposureTime " + std::to_string(*s.exposure_us) + " us is outside [" + std::to_string(lo) +
                                ", " + std::to_string(hi) + "] us"));
      arv_camera_set_exposure_time(camera_, *s.exposure_us, &error);
      if (error != nullptr) return from_gerror(error, where("setting ExposureTime"));
    }

    if (s.gain_db) {
      double lo = 0, hi = 0;
      arv_camera_get_gain_bounds(camera_, &lo, &hi, &error);
      if (error != nullptr) return from_gerror(error, where("Gain is not available"), ErrorCode::kUnsupported);
      if (*s.gain_db < lo || *s.gain_db > hi)
        return OutOfRange(where("Gain " + std::to_string(*s.gain_db) + " dB is outside [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "] dB"));
      arv_camera_set_gain(camera_, *s.gain_db, &error);
      if (error != nullptr) return from_gerror(error, where("setting Gain"));
    }

    if (s.frame_rate_hz) {
      if (!arv_camera_is_frame_rate_available(camera_, nullptr))
        return Unsupported(where("AcquisitionFrameRate is not available on this camera"));
      double lo = 0, hi = 0;
      arv_camera_get_frame_rate_bounds(camera_, &lo, &hi, &error);
      if (error != nullptr) return from_gerror(error, where("reading the AcquisitionFrameRate bounds"));
      if (*s.frame_rate_hz < lo || *s.frame_rate_hz > hi)
        return OutOfRange(where("AcquisitionFrameRate " + std::to_string(*s.frame_rate_hz) + " Hz is outside [" +
                                std::to_string(lo) + ", " + std::to_string(hi) + "] Hz"));
      arv_camera_set_frame_rate(camera_, *s.frame_rate_hz, &error);
      if (error != nullptr) return from_gerror(error, where("setting AcquisitionFrameRate"));
    }

    FRO_RETURN_IF_ERROR(configure_trigger(s));
    buffer_count_ = s.buffer_count;
    return refresh_info();
  }

  CameraInfo info() const override { return info_; }

  Status start() override {
    if (stream_ != nullptr) return FailedPrecondition(where("start: already streaming"));
    if (control_lost_.load()) return Disconnected(where("the camera's control channel was lost"));
    GError* error = nullptr;
    const guint payload = arv_camera_get_payload(camera_, &error);
    if (error != nullptr) return from_gerror(error, where("reading PayloadSize"));
    if (payload == 0) return DeviceError(where("the camera reports a payload of 0 bytes"));
    stream_ = arv_camera_create_stream(camera_, nullptr, nullptr, &error);
    if (stream_ == nullptr) return from_gerror(error, where("creating the stream"), ErrorCode::kIo);
    for (int i = 0; i < buffer_count_; ++i) arv_stream_push_buffer(stream_, arv_buffer_new_allocate(payload));
    arv_camera_set_acquisition_mode(camera_, ARV_ACQUISITION_MODE_CONTINUOUS, &error);
    if (error == nullptr) arv_camera_start_acquisition(camera_, &error);
    if (error != nullptr) {
      Status status = from_gerror(error, where("starting the acquisition"));
      release_stream();
      return status;
    }
    stats_ = {};
    last_frame_id_.reset();
    info_.payload_bytes = payload;
    return Status::Ok();
  }

  Status trigger() override {
    if (info_.trigger != TriggerMode::kSoftware)
      return Unsupported(where("trigger(): the camera is not in software-trigger mode"));
    if (stream_ == nullptr) return FailedPrecondition(where("trigger(): not started"));
    GError* error = nullptr;
    arv_camera_software_trigger(camera_, &error);
    if (error != nullptr) return from_gerror(error, where("TriggerSoftware"));
    return Status::Ok();
  }

  Result<Frame> grab(std::chrono::milliseconds timeout) override {
    if (stream_ == nullptr) return FailedPrecondition(where("grab(): not started"));
    if (timeout.count() < 0) return InvalidArgument(where("grab(): timeout " + std::to_string(timeout.count()) + " ms is negative"));
    const auto deadline = Clock::now() + timeout;
    // Waits in short slices so a lost control channel is seen within one slice, not at the deadline.
    constexpr auto kSlice = std::chrono::milliseconds(100);
    for (;;) {
      if (control_lost_.load()) return Disconnected(where("the camera's control channel was lost"));
      const auto now = Clock::now();
      if (now >= deadline) {
        ++stats_.timeouts;
        return Timeout(where("no complete frame within " + std::to_string(timeout.count()) + " ms (" +
                             std::to_string(stats_.incomplete) + " incomplete so far)"));
      }
      const auto wait = std::min<Clock::duration>(deadline - now, kSlice);
      const auto wait_us = std::max<int64_t>(1, std::chrono::duration_cast<std::chrono::microseconds>(wait).count());
      ArvBuffer* buffer = arv_stream_timeout_pop_buffer(stream_, static_cast<guint64>(wait_us));
      if (buffer == nullptr) continue;
      Result<Frame> frame = take(buffer);
      arv_stream_push_buffer(stream_, buffer);  // back into the pool at once: the frame is a copy
      if (frame.ok()) return frame;
      if (frame.status().code() != ErrorCode::kCancelled) return frame.status();
      // kCancelled marks an incomplete buffer: counted, and the wait goes on.
    }
  }

  Status stop() override {
    if (stream_ == nullptr) return Status::Ok();
    GError* error = nullptr;
    arv_camera_stop_acquisition(camera_, &error);
    Status status = error != nullptr ? from_gerror(error, where("stopping the acquisition")) : Status::Ok();
    if (control_lost_.load()) status = Status::Ok();  // nothing left to stop
    update_transport_stats();
    release_stream();
    return status;
  }

  CaptureStats stats() const override {
    CaptureStats out = stats_;
    if (stream_ != nullptr) add_transport_stats(out);
    return out;
  }

 private:
  static void on_control_lost(ArvDevice*, gpointer self) { static_cast<AravisCamera*>(self)->control_lost_.store(true); }

  static bool from_arv_format_name_ok(PixelFormat f) {
    return std::any_of(std::begin(kArvFormats), std::end(kArvFormats), [f](const ArvFormat& a) { return a.format == f; });
  }

  std::string where(const std::string& what) const { return "aravis:" + id_ + ": " + what; }

  Status configure_trigger(const CameraSettings& s) {
    GError* error = nullptr;
    if (s.trigger == TriggerMode::kFreeRun) {
      arv_camera_clear_triggers(camera_, &error);
      if (error != nullptr) return from_gerror(error, where("clearing the triggers"));
      info_.trigger = TriggerMode::kFreeRun;
      info_.trigger_source.clear();
      return Status::Ok();
    }
    const std::string source = s.trigger == TriggerMode::kSoftware ? "Software" : s.trigger_source;
    guint n = 0;
    const char** listed = arv_camera_dup_available_trigger_sources(camera_, &n, nullptr);
    const auto sources = dup_strings(listed, n);
    if (std::find(sources.begin(), sources.end(), source) == sources.end())
      return Unsupported(where("TriggerSource " + source + ": the camera offers " + (sources.empty() ? "none" : join(sources))));
    if (s.trigger == TriggerMode::kSoftware) {
      gboolean supported = arv_camera_is_software_trigger_supported(camera_, &error);
      if (error != nullptr) return from_gerror(error, where("checking TriggerSoftware"));
      if (!supported) return Unsupported(where("the camera has no TriggerSoftware command"));
    }
    arv_camera_set_trigger(camera_, source.c_str(), &error);  // TriggerSelector FrameStart, TriggerMode On
    if (error != nullptr) return from_gerror(error, where("setting TriggerSource " + source));
    info_.trigger = s.trigger;
    info_.trigger_source = source;
    return Status::Ok();
  }

  Status refresh_info() {
    GError* error = nullptr;
    info_.uri = "aravis:" + id_;
    gint x = 0, y = 0, w = 0, h = 0;
    arv_camera_get_region(camera_, &x, &y, &w, &h, &error);
    if (error != nullptr) return from_gerror(error, where("reading the region"));
    info_.offset_x = x;
    info_.offset_y = y;
    info_.width = w;
    info_.height = h;
    const ArvPixelFormat arv = arv_camera_get_pixel_format(camera_, &error);
    if (error != nullptr) return from_gerror(error, where("reading PixelFormat"));
    const char* name = arv_camera_get_pixel_format_as_string(camera_, nullptr);
    info_.device_format = name ? name : "";
    Result<PixelFormat> format = from_arv_format(arv);
    if (format.ok()) {
      info_.pixel_format = *format;
      info_.bits_per_sample = pixel_format_bits(*format);
    }
    if (arv_camera_is_exposure_time_available(camera_, nullptr)) info_.exposure_us = arv_camera_get_exposure_time(camera_, nullptr);
    if (arv_camera_is_gain_available(camera_, nullptr)) info_.gain_db = arv_camera_get_gain(camera_, nullptr);
    if (arv_camera_is_frame_rate_available(camera_, nullptr)) info_.frame_rate_hz = arv_camera_get_frame_rate(camera_, nullptr);
    info_.buffer_count = buffer_count_;
    info_.bytes_per_line = static_cast<int>(static_cast<size_t>(w) * raw_bytes_per_pixel(info_.pixel_format));
    return Status::Ok();
  }

  // Turns a popped buffer into a Frame; kCancelled for an incomplete one (counted here).
  Result<Frame> take(ArvBuffer* buffer) {
    const uint64_t id = arv_buffer_get_frame_id(buffer);
    // Block id 0 is never sent (GigE Vision): a buffer carrying it lost its leader, so its id is unknown.
    if (id != 0) {
      const int64_t step = last_frame_id_ ? aravis_frame_id_step(*last_frame_id_, id) : 1;
      if (step >= 1) {
        stats_.dropped += static_cast<uint64_t>(step - 1);
        last_frame_id_ = id;
      } else if (step < 0 && stats_.dropped > 0) {
        --stats_.dropped;  // a late buffer (an incomplete frame finalised after its successor) was counted as lost
      }
    }
    if (arv_buffer_get_status(buffer) != ARV_BUFFER_STATUS_SUCCESS ||
        arv_buffer_get_payload_type(buffer) != ARV_BUFFER_PAYLOAD_TYPE_IMAGE) {
      ++stats_.incomplete;
      return Cancelled("incomplete");
    }
    FRO_ASSIGN_OR_RETURN(PixelFormat format, from_arv_format(arv_buffer_get_image_pixel_format(buffer)));
    size_t size = 0;
    const auto* data = static_cast<const uint8_t*>(arv_buffer_get_image_data(buffer, &size));
    const int width = arv_buffer_get_image_width(buffer), height = arv_buffer_get_image_height(buffer);
    gint pad_x = 0, pad_y = 0;
    arv_buffer_get_image_padding(buffer, &pad_x, &pad_y);
    const size_t stride = static_cast<size_t>(width) * raw_bytes_per_pixel(format) + static_cast<size_t>(std::max(0, pad_x));
    Result<cv::Mat> image = decode_pixels(format, data, size, width, height, stride);
    if (!image.ok()) {
      ++stats_.incomplete;  // a short payload is a frame that did not arrive whole
      return Cancelled("undecodable");
    }
    Frame frame;
    frame.image = std::move(image).value();
    frame.frame_id = id;
    frame.source_format = format;
    uint64_t ts = arv_buffer_get_timestamp(buffer);
    if (ts == 0) ts = arv_buffer_get_system_timestamp(buffer);
    frame.timestamp_ns = static_cast<int64_t>(ts);
    ++stats_.frames;
    return frame;
  }

  void add_transport_stats(CaptureStats& out) const {
    guint64 completed = 0, failures = 0, underruns = 0;
    arv_stream_get_statistics(stream_, &completed, &failures, &underruns);
    out.underruns = base_underruns_ + underruns;
    if (ARV_IS_GV_STREAM(stream_)) {
      guint64 resent = 0, missing = 0;
      arv_gv_stream_get_statistics(ARV_GV_STREAM(stream_), &resent, &missing);
      out.resent_packets = base_resent_ + resent;
      out.missing_packets = base_missing_ + missing;
    }
  }

  void update_transport_stats() {
    CaptureStats now = stats_;
    add_transport_stats(now);
    stats_ = now;
    base_underruns_ = now.underruns;
    base_resent_ = now.resent_packets;
    base_missing_ = now.missing_packets;
  }

  void release_stream() {
    g_object_unref(stream_);  // stops the receiving thread and frees the pool
    stream_ = nullptr;
  }

  ArvCamera* camera_;
  std::string id_;
  ArvStream* stream_ = nullptr;
  gulong control_lost_handler_ = 0;
  std::atomic<bool> control_lost_{false};
  int buffer_count_ = CameraSettings{}.buffer_count;
  CameraInfo info_;
  CaptureStats stats_;
  uint64_t base_underruns_ = 0, base_resent_ = 0, base_missing_ = 0;
  std::optional<uint64_t> last_frame_id_;
};

}  // namespace

int64_t aravis_frame_id_step(uint64_t previous, uint64_t next) {
  constexpr uint64_t kMax16 = 0xFFFF;
  if (previous <= kMax16 && next <= kMax16 && previous >= 1 && next >= 1) {
    // 16-bit ids run 1..65535: distances are taken modulo 65535, the nearer direction wins.
    const int64_t forward = static_cast<int64_t>((next + kMax16 - previous) % kMax16);
    return forward <= static_cast<int64_t>(kMax16 / 2) ? forward : forward - static_cast<int64_t>(kMax16);
  }
  return static_cast<int64_t>(next) - static_cast<int64_t>(previous);
}

uint64_t aravis_frames_missed(uint64_t previous, uint64_t next) {
  const int64_t step = aravis_frame_id_step(previous, next);
  return step > 1 ? static_cast<uint64_t>(step - 1) : 0;
}

Result<std::unique_ptr<Camera>> open_aravis_camera(const std::string& device) {
  if (device.rfind("Fake", 0) == 0) enable_fake_interface();
  GError* error = nullptr;
  ArvCamera* camera = arv_camera_new(device.empty() ? nullptr : device.c_str(), &error);
  if (camera == nullptr)
    return from_gerror(error, "aravis:" + device + ": no such camera (give its IP address or an id Aravis lists)",
                       ErrorCode::kNotFound);
  auto out = std::make_unique<AravisCamera>(camera, device);
  FRO_RETURN_IF_ERROR(out->init());
  return std::unique_ptr<Camera>(std::move(out));
}

}  // namespace fro::capture
