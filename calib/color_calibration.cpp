#include "calib/color_calibration.h"

#include <chrono>
#include <cmath>
#include <map>

#include <opencv2/imgproc.hpp>

#include "calib/detect.h"
#include "display/patterns.h"

namespace fro::calib {

namespace {

constexpr std::array<display::Channel, 3> kDisplayChannel = {display::Channel::kR, display::Channel::kG, display::Channel::kB};

}  // namespace

cv::Point2d corrected_position(const ChannelAlignment& a, cv::Size size, cv::Point2d p) {
  const cv::Point2d k((size.width - 1) / 2.0, (size.height - 1) / 2.0);
  return {k.x + a.scale[0] * (p.x - k.x) + a.offset_px[0], k.y + a.scale[1] * (p.y - k.y) + a.offset_px[1]};
}

Status validate(const ColorCalibrationOptions& o) {
  if (o.dots.width < 3 || o.dots.height < 3 || o.dots.area() > 2000)
    return InvalidArgument("colour calibration: the dot grid must be at least 3 x 3 and at most 2000 dots, got " +
                           std::to_string(o.dots.width) + " x " + std::to_string(o.dots.height));
  if (!(o.grid_fill > 0.1 && o.grid_fill <= 1.0))
    return InvalidArgument("colour calibration: grid_fill must be in (0.1, 1], got " + std::to_string(o.grid_fill));
  if (!(o.dot_sigma_px >= 0.7 && o.dot_sigma_px <= 20))
    return InvalidArgument("colour calibration: dot_sigma_px must be 0.7 .. 20, got " + std::to_string(o.dot_sigma_px));
  if (o.frames_averaged < 1 || o.frames_averaged > 256)
    return InvalidArgument("colour calibration: frames_averaged must be 1 .. 256, got " + std::to_string(o.frames_averaged));
  if (!std::isfinite(o.stage_angle_deg) || std::abs(o.stage_angle_deg) >= 60)
    return InvalidArgument("colour calibration: stage_angle_deg must be within +-60");
  return validate(o.fit);
}

Result<ColorCalibrationReport> calibrate_color(const RigIo& io, const ColorCalibrationOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  FRO_RETURN_IF_ERROR(validate(io));
  FRO_RETURN_IF_ERROR(validate(o));
  FRO_ASSIGN_OR_RETURN(RigSession session, RigSession::open(io));
  FRO_RETURN_IF_ERROR(io.move_stage_to(o.stage_angle_deg).with_context("stage to " + std::to_string(o.stage_angle_deg) + " deg"));
  const size_t n_layers = io.panels.size();
  const optics::ImageSampling& cam = io.camera_sampling;
  const double turn = optics::deg_to_rad(o.stage_angle_deg);

  ColorCalibrationReport rep;
  std::vector<DotObservation> obs;
  std::vector<cv::Size> sizes;
  std::vector<std::vector<cv::Point2d>> grids;
  std::vector<display::DotGridPattern> patterns;
  for (size_t j = 0; j < n_layers; ++j) {
    const optics::ImageSampling& ls = io.layers.layers[j].sampling;
    sizes.push_back(io.panels[j]->size());
    // The grid covers what the camera sees of the panel (nominally: the camera at the resting pupil).
    const double half_u = std::min(ls.tangent_span_x(), cam.tangent_span_x()) / 2 * o.grid_fill;
    const double half_v = std::min(ls.tangent_span_y(), cam.tangent_span_y()) / 2 * o.grid_fill;
    const double u_mid = std::tan(turn);
    display::DotGridPattern g;
    g.size = sizes.back();
    g.count = o.dots;
    g.sigma_px = o.dot_sigma_px;
    const double span_x = (ls.col_of_u(u_mid + half_u) - ls.col_of_u(u_mid - half_u));
    const double span_y = (ls.row_of_v(-half_v) - ls.row_of_v(half_v));
    g.pitch_px = {span_x / (o.dots.width - 1), span_y / (o.dots.height - 1)};
    g.centre = cv::Point2d(ls.col_of_u(u_mid), (g.size.height - 1) / 2.0);
    FRO_RETURN_IF_ERROR(display::validate(g));
    grids.push_back(display::dot_centres(g));
    patterns.push_back(g);
  }

  // Nominal camera position of a panel point, for matching (the exact mapping comes from the fit).
  auto predicted = [&](size_t j, cv::Point2d p) {
    const optics::ImageSampling& ls = io.layers.layers[j].sampling;
    const double u = ls.u_of_col(p.x), v = ls.v_of_row(p.y);
    const double uc = (u - std::tan(turn)) / (1 + u * std::tan(turn));  // turned camera, pinhole at the pupil
    const double vc = v / (u * std::sin(turn) + std::cos(turn));
    return cv::Point2d(cam.col_of_u(uc), cam.row_of_v(vc));
  };
  const double gain = (cam.width / cam.tangent_span_x()) / (io.layers.layers[0].sampling.width / io.layers.layers[0].sampling.tangent_span_x());

  // The grid of layer j in one channel, drawn where `correction` puts it: a regular grid again,
  // its pitch scaled by s and its centre moved to k + s (c - k) + o.
  auto grid_image = [&](size_t j, int channel, const ChannelAlignment& correction) -> Result<cv::Mat> {
    display::DotGridPattern g = patterns[j];
    g.colour.channel = kDisplayChannel[static_cast<size_t>(channel)];
    g.pitch_px = {g.pitch_px.x * correction.scale[0], g.pitch_px.y * correction.scale[1]};
    g.centre = corrected_position(correction, sizes[j], *patterns[j].centre);
    return display::render_dot_grid(g);
  };
  auto capture_grid = [&](size_t j, int channel, const ChannelAlignment& correction,
                          const std::vector<cv::Point2d>& nominal) -> Result<GridMatch> {
    std::vector<cv::Mat> layers(n_layers);
    FRO_ASSIGN_OR_RETURN(layers[j], grid_image(j, channel, correction));
    FRO_RETURN_IF_ERROR(session.show(layers));
    FRO_RETURN_IF_ERROR(session.set_focus(io.layers.layers[j].depth_d));
    FRO_ASSIGN_OR_RETURN(cv::Mat img, session.capture_mean(o.frames_averaged));
    DotDetectOptions d;
    d.sigma_px = o.dot_sigma_px * gain;
    FRO_ASSIGN_OR_RETURN(auto dots, detect_dots(img, d));
    std::vector<cv::Point2d> expect;
    for (const cv::Point2d& p : nominal) expect.push_back(predicted(j, p));
    const double pitch = gain * std::min(std::abs(grids[j][1].x - grids[j][0].x), std::abs(grids[j][o.dots.width].y - grids[j][0].y));
    return match_grid(dots, expect, pitch);
  };

  if (o.auto_exposure) {
    std::vector<cv::Mat> layers(n_layers);
    FRO_ASSIGN_OR_RETURN(layers[0], grid_image(0, o.fit.reference_channel, ChannelAlignment{}));
    FRO_RETURN_IF_ERROR(session.show(layers));
    FRO_RETURN_IF_ERROR(session.set_focus(io.layers.layers[0].depth_d));
    FRO_RETURN_IF_ERROR(auto_expose(session));
  }
  for (size_t j = 0; j < n_layers; ++j) {
    for (int c = 0; c < 3; ++c) {
      Result<GridMatch> m = capture_grid(j, c, ChannelAlignment{}, grids[j]);
      if (!m.ok()) return m.status().with_context("layer " + std::to_string(j) + " channel " + kChannelNames[static_cast<size_t>(c)]);
      rep.dots_missing += static_cast<int>(grids[j].size()) - m->matched;
      rep.dots_spurious += m->unmatched_detections;
      for (size_t k = 0; k < grids[j].size(); ++k)
        if (m->observed[k]) obs.push_back({static_cast<int>(j), c, static_cast<int>(k), grids[j][k], *m->observed[k]});
    }
  }
  FRO_ASSIGN_OR_RETURN(rep.fit, fit_color(obs, sizes, o.fit));

  if (o.verify) {
    // The corrected grids of each non-reference channel against the reference's own capture.
    std::map<std::pair<size_t, size_t>, cv::Point2d> reference;
    for (const DotObservation& d : obs)
      if (d.channel == o.fit.reference_channel) reference[{static_cast<size_t>(d.layer), static_cast<size_t>(d.dot)}] = d.camera;
    double s = 0;
    int n = 0;
    for (size_t j = 0; j < n_layers; ++j) {
      for (int c = 0; c < 3; ++c) {
        if (c == o.fit.reference_channel) continue;
        FRO_ASSIGN_OR_RETURN(GridMatch m, capture_grid(j, c, rep.fit.layers[j].channels[static_cast<size_t>(c)], grids[j]));
        for (size_t k = 0; k < grids[j].size(); ++k) {
          auto it = reference.find({j, k});
          if (!m.observed[k] || it == reference.end()) continue;
          const cv::Point2d e = *m.observed[k] - it->second;
          if (std::hypot(e.x, e.y) > o.fit.outlier_threshold_camera_px) continue;
          s += e.dot(e);
          ++n;
        }
      }
    }
    rep.fringe_rms_measured_px = n > 0 ? std::sqrt(s / n) / rep.fit.camera_px_per_panel_px : -1;
  }
  FRO_RETURN_IF_ERROR(session.show(std::vector<cv::Mat>(n_layers)));

  ColorCalibration& cal = rep.calibration;
  cal.time_utc = utc_now_iso8601();
  cal.reference_channel = o.fit.reference_channel;
  cal.dots_x = o.dots.width;
  cal.dots_y = o.dots.height;
  cal.frames_averaged = o.frames_averaged;
  cal.dots_detected = static_cast<int>(obs.size());
  cal.dots_rejected = rep.fit.outliers;
  cal.residual_rms_before_px = rep.fit.residual_rms_before_px;
  cal.residual_rms_after_px = rep.fit.residual_rms_after_px;
  cal.layers = rep.fit.layers;
  rep.frames = session.frames_grabbed();
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace fro::calib
