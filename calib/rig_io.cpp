#include "calib/rig_io.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "display/patterns.h"

namespace fro::calib {

Status validate(const RigIo& io) {
  if (io.panels.empty()) return InvalidArgument("rig: no panels");
  for (size_t i = 0; i < io.panels.size(); ++i)
    if (!io.panels[i]) return InvalidArgument("rig: panel " + std::to_string(i) + " is null");
  if (!io.camera) return InvalidArgument("rig: no camera");
  if (!io.move_stage_to) return InvalidArgument("rig: no stage (move_stage_to is empty)");
  FRO_RETURN_IF_ERROR(optics::validate(io.layers).with_context("rig: layers"));
  if (io.layers.layers.size() != io.panels.size())
    return InvalidArgument("rig: " + std::to_string(io.panels.size()) + " panels but " +
                           std::to_string(io.layers.layers.size()) + " layers");
  for (size_t i = 0; i < io.panels.size(); ++i) {
    const auto& s = io.layers.layers[i].sampling;
    const cv::Size size = io.panels[i]->size();
    if (size.width != s.width || size.height != s.height)
      return InvalidArgument("rig: panel " + std::to_string(i) + " is " + std::to_string(size.width) + "x" +
                             std::to_string(size.height) + " but layer " + std::to_string(i) + " is sampled " +
                             std::to_string(s.width) + "x" + std::to_string(s.height));
  }
  FRO_RETURN_IF_ERROR(optics::validate(io.camera_sampling, "rig: camera"));
  if (!std::isfinite(io.nominal_axis_distance_mm) || io.nominal_axis_distance_mm <= 0)
    return InvalidArgument("rig: nominal_axis_distance_mm must be > 0, got " + std::to_string(io.nominal_axis_distance_mm));
  if (io.output.panels.size() != io.panels.size())
    return InvalidArgument("rig: output has " + std::to_string(io.output.panels.size()) + " panel configs for " +
                           std::to_string(io.panels.size()) + " panels");
  if (io.settle_frames < 0 || io.settle_frames > 100)
    return InvalidArgument("rig: settle_frames must be 0 .. 100, got " + std::to_string(io.settle_frames));
  if (io.grab_timeout.count() <= 0) return InvalidArgument("rig: grab_timeout must be > 0");
  return capture::validate(io.camera_settings).with_context("rig: camera settings");
}

RigSession::RigSession(const RigIo& io) : io_(&io), settings_(io.camera_settings) {}
RigSession::RigSession(RigSession&& o) noexcept
    : io_(o.io_),
      pipeline_(std::move(o.pipeline_)),
      settings_(std::move(o.settings_)),
      region_(o.region_),
      focus_supported_(o.focus_supported_),
      started_(o.started_),
      frames_grabbed_(o.frames_grabbed_),
      frame_index_(o.frame_index_) {
  o.started_ = false;
}
RigSession::~RigSession() {
  if (started_) io_->camera->stop().ok();  // best effort: the session is over either way
}

Result<RigSession> RigSession::open(const RigIo& io) {
  FRO_RETURN_IF_ERROR(validate(io));
  RigSession s(io);
  display::OutputPipelineOptions out = io.output;
  for (auto& p : out.panels) p.alignment = display::LayerAlignment{};  // measure the bare optics
  FRO_ASSIGN_OR_RETURN(display::OutputPipeline pipeline, display::OutputPipeline::create(out));
  s.pipeline_.emplace(std::move(pipeline));
  io.camera->stop().ok();  // it may be running from before; configure needs it stopped
  FRO_RETURN_IF_ERROR(io.camera->configure(s.settings_).with_context("calib: camera"));
  FRO_RETURN_IF_ERROR(io.camera->start().with_context("calib: camera"));
  s.started_ = true;
  return s;
}

Status RigSession::show(const std::vector<cv::Mat>& linear_layers) {
  if (linear_layers.size() != io_->panels.size())
    return InvalidArgument("calib: " + std::to_string(linear_layers.size()) + " layer images for " +
                           std::to_string(io_->panels.size()) + " panels");
  for (size_t j = 0; j < linear_layers.size(); ++j) {
    const cv::Size size = io_->panels[j]->size();
    const cv::Mat linear = linear_layers[j].empty() ? display::black_image(size) : linear_layers[j];
    cv::Mat encoded;
    FRO_RETURN_IF_ERROR(pipeline_->process(j, linear, frame_index_, encoded));
    FRO_RETURN_IF_ERROR(io_->panels[j]->show(encoded).with_context("panel " + std::to_string(j)));
  }
  for (size_t j = 0; j < io_->panels.size(); ++j)
    FRO_RETURN_IF_ERROR(io_->panels[j]->commit().with_context("panel " + std::to_string(j)));
  ++frame_index_;
  return Status::Ok();
}

Status RigSession::set_region(std::optional<cv::Rect> region) {
  capture::CameraSettings s = settings_;
  s.region = region;
  FRO_RETURN_IF_ERROR(io_->camera->stop());
  started_ = false;
  FRO_RETURN_IF_ERROR(io_->camera->configure(s).with_context("calib: camera region"));
  settings_ = s;
  region_ = region;
  FRO_RETURN_IF_ERROR(io_->camera->start());
  started_ = true;
  return Status::Ok();
}

Status RigSession::set_focus(double focus_d) {
  if (!focus_supported_) return Status::Ok();
  capture::CameraSettings s = settings_;
  s.focus_d = focus_d;
  Status st = io_->camera->configure(s);
  if (st.code() == ErrorCode::kUnsupported) {
    focus_supported_ = false;
    return Status::Ok();
  }
  FRO_RETURN_IF_ERROR(st.with_context("calib: camera focus"));
  settings_ = s;
  return Status::Ok();
}

Status RigSession::set_exposure_us(double exposure_us) {
  capture::CameraSettings s = settings_;
  s.exposure_us = exposure_us;
  FRO_RETURN_IF_ERROR(io_->camera->configure(s).with_context("calib: camera exposure"));
  settings_ = s;
  return Status::Ok();
}

double RigSession::exposure_us() const {
  return settings_.exposure_us ? *settings_.exposure_us : io_->camera->info().exposure_us;
}

Result<cv::Mat> RigSession::grab_one() {
  if (settings_.trigger == capture::TriggerMode::kSoftware) FRO_RETURN_IF_ERROR(io_->camera->trigger());
  FRO_ASSIGN_OR_RETURN(capture::Frame frame, io_->camera->grab(io_->grab_timeout));
  ++frames_grabbed_;
  const cv::Mat& img = frame.image;
  double full_scale = 255.0;
  if (img.depth() == CV_16U) full_scale = std::ldexp(1.0, std::max(1, io_->camera->info().bits_per_sample)) - 1.0;
  else if (img.depth() != CV_8U)
    return Unsupported("calib: camera frames must be 8 or 16 bits per sample, got OpenCV depth " + std::to_string(img.depth()));
  cv::Mat f;
  if (img.channels() == 1) {
    img.convertTo(f, CV_32F, 1.0 / full_scale);
  } else if (img.channels() == 3) {
    cv::Mat f3;
    img.convertTo(f3, CV_32F, 1.0 / full_scale);
    cv::transform(f3, f, cv::Matx13f(1.f / 3, 1.f / 3, 1.f / 3));
  } else {
    return Unsupported("calib: camera frames must have 1 or 3 channels, got " + std::to_string(img.channels()));
  }
  return f;
}

Result<cv::Mat> RigSession::capture_mean(int frames) {
  if (frames < 1 || frames > 1000) return InvalidArgument("calib: frames to average must be 1 .. 1000, got " + std::to_string(frames));
  for (int i = 0; i < io_->settle_frames; ++i) FRO_RETURN_IF_ERROR(grab_one().status());
  cv::Mat sum;
  for (int i = 0; i < frames; ++i) {
    FRO_ASSIGN_OR_RETURN(cv::Mat f, grab_one());
    if (sum.empty()) sum = f;
    else if (f.size() != sum.size()) return InternalError("calib: the camera changed frame size while averaging");
    else sum += f;
  }
  return cv::Mat(sum / static_cast<double>(frames));
}

Status auto_expose(RigSession& session, double target, int frames) {
  if (!(target >= 0.5 && target <= 0.9)) return InvalidArgument("auto exposure target must be 0.5 .. 0.9, got " + std::to_string(target));
  double exposure = session.exposure_us();
  if (!(exposure > 0)) exposure = 10000.0;
  for (int step = 0; step < 6; ++step) {
    FRO_RETURN_IF_ERROR(session.set_exposure_us(exposure));
    FRO_ASSIGN_OR_RETURN(cv::Mat img, session.capture_mean(frames));
    double peak = 0;
    cv::Mat smooth;
    cv::blur(img, smooth, cv::Size(3, 3));  // a hot pixel is not the pattern's peak
    cv::minMaxLoc(smooth, nullptr, &peak);
    if (peak >= 0.98) {
      exposure *= 0.4;  // clipped: the peak says nothing about how far over
      continue;
    }
    if (peak < 1e-4) return FailedPrecondition("auto exposure: the camera sees no light from the pattern");
    const double next = exposure * target / peak;
    if (std::abs(next / exposure - 1.0) < 0.08) return Status::Ok();
    exposure = std::clamp(next, 10.0, 2e6);
  }
  return session.set_exposure_us(exposure);
}

}  // namespace fro::calib
