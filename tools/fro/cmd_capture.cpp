// fro capture: grab N frames from a camera by URI, report what the camera negotiated, the frame
// rate it sustained and what it lost, and write the frames as PNG (16-bit where the format is).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "capture/camera.h"
#include "core/atomic_file.h"
#include "sim/rig.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"
#include "tools/plot/plot.h"

namespace fro {
namespace {

using Clock = std::chrono::steady_clock;

constexpr size_t kMaxHeldBytes = size_t{2} << 30;  // frames are held in memory until the capture ends

struct CapturedFrame {
  capture::Frame frame;
  double host_s = 0;  // seconds since start(), when grab() returned it
};

// "1280x720" or "640x480+16+8" -> a region.
Result<cv::Rect> parse_region(const std::string& text) {
  const auto plus = text.find('+');
  FRO_ASSIGN_OR_RETURN(auto size, cli::parse_size(text.substr(0, plus), "--region"));
  cv::Rect r(0, 0, size.first, size.second);
  if (plus != std::string::npos) {
    const std::string rest = text.substr(plus + 1);
    const auto plus2 = rest.find('+');
    if (plus2 == std::string::npos) return InvalidArgument("--region '" + text + "': expected WxH or WxH+X+Y");
    FRO_ASSIGN_OR_RETURN(double x, cli::parse_number(rest.substr(0, plus2), "--region offset x"));
    FRO_ASSIGN_OR_RETURN(double y, cli::parse_number(rest.substr(plus2 + 1), "--region offset y"));
    if (x < 0 || y < 0 || x != std::floor(x) || y != std::floor(y))
      return InvalidArgument("--region '" + text + "': offsets must be whole numbers >= 0");
    r.x = static_cast<int>(x);
    r.y = static_cast<int>(y);
  }
  return r;
}

class CaptureCommand final : public cli::Command {
 public:
  std::string name() const override { return "capture"; }
  std::string summary() const override { return "Grab frames from a camera (aravis:, v4l2:, sim:) and write them as PNG"; }
  void declare(cli::Options& o) override {
    o.option("--camera", &uri_, "Camera URI: aravis:<id or IP>, v4l2:/dev/videoN, sim: (or sim:seed=3,bayer,...)");
    o.option("--count", &count_, "Frames to capture");
    o.option("--exposure-us", &exposure_, "ExposureTime in microseconds (default: leave the camera's)");
    o.option("--gain-db", &gain_, "Gain in dB (default: leave the camera's)");
    o.option("--format", &format_, "PixelFormat: Mono8, Mono16, RGB8, BayerRG8/GR8/GB8/BG8, YUYV, MJPEG");
    o.option("--region", &region_, "Region WxH or WxH+X+Y (default: the camera's)");
    o.option("--fps", &fps_, "AcquisitionFrameRate in Hz (default: the camera's)");
    o.option("--trigger", &trigger_, "free_run, software (fired before each grab) or hardware");
    o.option("--trigger-source", &trigger_source_, "Line for a hardware trigger, e.g. Line0");
    o.option("--buffers", &buffers_, "Stream buffers in the pool");
    o.option("--timeout-ms", &timeout_ms_, "Longest wait for one frame");
    o.option("--max-timeouts", &max_timeouts_, "Grabs that may time out before the capture fails");
    o.option("--out", &out_dir_, "Folder for frame_NNNN.png (created; omit to write nothing)");
  }

  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = capture();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    const auto& j = *out;
    char line[512];
    std::snprintf(line, sizeof line,
                  "%s: %s %dx%d %s\n%d frames, %.2f fps (device clock), %d dropped, %d incomplete, %d timeouts%s%s",
                  j["camera"].get<std::string>().c_str(), j["info"]["model"].get<std::string>().c_str(),
                  j["info"]["width"].get<int>(), j["info"]["height"].get<int>(),
                  j["info"]["pixel_format"].get<std::string>().c_str(), j["frames"].get<int>(), j["fps"].get<double>(),
                  j["dropped"].get<int>(), j["incomplete"].get<int>(), j["timeouts"].get<int>(),
                  out_dir_.empty() ? "" : "\nwritten to ", out_dir_.c_str());
    return cli::emit(ctx, j, line);
  }

 private:
  Result<capture::CameraSettings> settings() const {
    capture::CameraSettings s;
    if (!exposure_.empty()) {
      FRO_ASSIGN_OR_RETURN(s.exposure_us, cli::parse_number(exposure_, "--exposure-us"));
    }
    if (!gain_.empty()) {
      FRO_ASSIGN_OR_RETURN(s.gain_db, cli::parse_number(gain_, "--gain-db"));
    }
    if (!fps_.empty()) {
      FRO_ASSIGN_OR_RETURN(s.frame_rate_hz, cli::parse_number(fps_, "--fps"));
    }
    if (!format_.empty()) {
      Result<capture::PixelFormat> f = capture::parse_pixel_format(format_);
      if (!f.ok()) return f.status().with_context("--format");
      s.pixel_format = *f;
    }
    if (!region_.empty()) {
      FRO_ASSIGN_OR_RETURN(s.region, parse_region(region_));
    }
    Result<capture::TriggerMode> mode = capture::parse_trigger_mode(trigger_);
    if (!mode.ok()) return mode.status().with_context("--trigger");
    s.trigger = *mode;
    if (!trigger_source_.empty()) s.trigger_source = trigger_source_;
    s.buffer_count = buffers_;
    FRO_RETURN_IF_ERROR(capture::validate(s));
    return s;
  }

  Result<std::unique_ptr<capture::Camera>> open_camera() {
    capture::CameraRegistry registry;
    capture::add_hardware_backends(registry);
    if (uri_.rfind("sim", 0) == 0 && (uri_.size() == 3 || uri_[3] == ':')) {
      // The simulated rig: "sim:" or a sim spec ("sim:seed=3,bayer"), whose one camera opens as "sim:".
      const std::string spec = uri_ == "sim:" ? "sim" : uri_;
      Result<sim::SimOptions> options = sim::parse_sim_spec(spec);
      if (!options.ok()) return options.status().with_context("--camera");
      FRO_ASSIGN_OR_RETURN(rig_, sim::SimRig::create(*options));
      display::PanelRegistry panels;
      sim::add_backends(rig_, registry, panels);
      return registry.open("sim:");
    }
    return registry.open(uri_);
  }

  Result<nlohmann::json> capture() {
    if (uri_.empty()) return InvalidArgument("--camera is required (aravis:<id or IP>, v4l2:/dev/videoN or sim:)");
    if (count_ < 1 || count_ > 100000) return InvalidArgument("--count must be in 1..100000, got " + std::to_string(count_));
    if (timeout_ms_ < 1) return InvalidArgument("--timeout-ms must be >= 1, got " + std::to_string(timeout_ms_));
    if (max_timeouts_ < 0) return InvalidArgument("--max-timeouts must be >= 0, got " + std::to_string(max_timeouts_));
    FRO_ASSIGN_OR_RETURN(capture::CameraSettings s, settings());
    if (!out_dir_.empty()) FRO_RETURN_IF_ERROR(make_folder(out_dir_, "--out"));

    FRO_ASSIGN_OR_RETURN(std::unique_ptr<capture::Camera> camera, open_camera());
    FRO_RETURN_IF_ERROR(camera->configure(s));
    const capture::CameraInfo info = camera->info();
    // Refuse a capture whose frames cannot be held, before streaming (bytes per decoded pixel: 3 for colour).
    const size_t channels = (info.pixel_format == capture::PixelFormat::kMono8 || info.pixel_format == capture::PixelFormat::kMono16) ? 1 : 3;
    const size_t frame_bytes = static_cast<size_t>(info.width) * info.height * channels * (info.bits_per_sample > 8 ? 2 : 1);
    if (frame_bytes * static_cast<size_t>(count_) > kMaxHeldBytes)
      return ResourceExhausted("--count " + std::to_string(count_) + " frames of " + std::to_string(frame_bytes) +
                               " bytes exceed the " + std::to_string(kMaxHeldBytes >> 20) + " MiB held in memory");

    std::vector<CapturedFrame> frames;
    frames.reserve(static_cast<size_t>(count_));
    FRO_RETURN_IF_ERROR(camera->start());
    const auto t0 = Clock::now();
    int timeouts = 0;
    Status failure;
    while (static_cast<int>(frames.size()) < count_) {
      if (s.trigger == capture::TriggerMode::kSoftware) {
        failure = camera->trigger();
        if (!failure.ok()) break;
      }
      Result<capture::Frame> f = camera->grab(std::chrono::milliseconds(timeout_ms_));
      if (!f.ok()) {
        if (f.status().code() == ErrorCode::kTimeout && timeouts < max_timeouts_) {
          ++timeouts;
          continue;
        }
        failure = f.status();
        break;
      }
      frames.push_back({std::move(f).value(), std::chrono::duration<double>(Clock::now() - t0).count()});
    }
    const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
    const capture::CaptureStats stats = camera->stats();
    Status stopped = camera->stop();
    if (!failure.ok())
      return failure.with_context("after " + std::to_string(frames.size()) + " of " + std::to_string(count_) + " frames (" +
                                  std::to_string(stats.dropped) + " dropped, " + std::to_string(stats.incomplete) +
                                  " incomplete)");
    FRO_RETURN_IF_ERROR(stopped);

    nlohmann::json records = nlohmann::json::array();
    for (size_t i = 0; i < frames.size(); ++i) {
      nlohmann::json r = {{"index", i},
                          {"frame_id", frames[i].frame.frame_id},
                          {"timestamp_ns", frames[i].frame.timestamp_ns},
                          {"host_s", frames[i].host_s}};
      if (!out_dir_.empty()) {
        char file[32];
        std::snprintf(file, sizeof file, "frame_%04zu.png", i);
        const std::string path = (std::filesystem::path(out_dir_) / file).string();
        FRO_RETURN_IF_ERROR(plot::write_png(path, frames[i].frame.image));
        r["file"] = path;
      }
      records.push_back(std::move(r));
    }

    // The sustained rate: frame intervals on the device clock, and on the host's as a cross-check.
    double fps = 0, host_fps = 0;
    if (frames.size() >= 2) {
      const double span_s = static_cast<double>(frames.back().frame.timestamp_ns - frames.front().frame.timestamp_ns) * 1e-9;
      if (span_s > 0) fps = static_cast<double>(frames.size() - 1) / span_s;
      const double host_span = frames.back().host_s - frames.front().host_s;
      if (host_span > 0) host_fps = static_cast<double>(frames.size() - 1) / host_span;
    }
    nlohmann::json j = {
        {"class", "CAPTURE"},
        {"camera", uri_},
        {"info",
         {{"model", info.model},
          {"vendor", info.vendor},
          {"serial", info.serial},
          {"width", info.width},
          {"height", info.height},
          {"offset_x", info.offset_x},
          {"offset_y", info.offset_y},
          {"pixel_format", std::string(capture::pixel_format_name(info.pixel_format))},
          {"device_format", info.device_format},
          {"bits_per_sample", info.bits_per_sample},
          {"exposure_us", info.exposure_us},
          {"gain_db", info.gain_db},
          {"frame_rate_hz", info.frame_rate_hz},
          {"trigger", std::string(capture::trigger_mode_name(info.trigger))},
          {"trigger_source", info.trigger_source},
          {"buffer_count", camera->info().buffer_count},
          {"payload_bytes", camera->info().payload_bytes},
          {"bytes_per_line", info.bytes_per_line},
          {"available_formats", info.available_formats}}},
        {"requested", count_},
        {"frames", frames.size()},
        {"dropped", stats.dropped},
        {"incomplete", stats.incomplete},
        {"timeouts", stats.timeouts},
        {"underruns", stats.underruns},
        {"missing_packets", stats.missing_packets},
        {"resent_packets", stats.resent_packets},
        {"fps", fps},
        {"host_fps", host_fps},
        {"wall_s", wall_s},
        {"timestamps_ns", nlohmann::json::array()},
        {"frame_records", records},
    };
    for (const auto& f : frames) j["timestamps_ns"].push_back(f.frame.timestamp_ns);
    if (!out_dir_.empty()) j["out"] = out_dir_;
    return j;
  }

  std::string uri_, exposure_, gain_, format_, region_, fps_, trigger_ = "free_run", trigger_source_, out_dir_;
  int count_ = 10, buffers_ = 8, timeout_ms_ = 5000, max_timeouts_ = 3;
  std::shared_ptr<sim::SimRig> rig_;  // keeps a simulated rig alive while its camera streams
};

}  // namespace
FRO_REGISTER_COMMAND("fro", CaptureCommand);
}  // namespace fro
