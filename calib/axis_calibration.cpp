#include "calib/axis_calibration.h"

#include <chrono>
#include <cmath>

#include "calib/detect.h"
#include "display/patterns.h"

namespace fro::calib {

namespace {

double camera_px_per_tangent_x(const optics::ImageSampling& s) { return s.width / s.tangent_span_x(); }
double camera_px_per_tangent_y(const optics::ImageSampling& s) { return s.height / s.tangent_span_y(); }

cv::Point2d centre_px(const optics::ImageSampling& s) { return {(s.width - 1) / 2.0, (s.height - 1) / 2.0}; }

}  // namespace

Status validate(const AxisCalibrationOptions& o) {
  if (o.stage_angles_deg.empty()) return InvalidArgument("axis calibration: no stage angles");
  if (o.frames_averaged < 1 || o.frames_averaged > 256)
    return InvalidArgument("axis calibration: frames_averaged must be 1 .. 256, got " + std::to_string(o.frames_averaged));
  if (!(o.cross_arm_px >= 6 && o.cross_arm_px <= 200))
    return InvalidArgument("axis calibration: cross_arm_px must be 6 .. 200, got " + std::to_string(o.cross_arm_px));
  if (!(o.cross_line_px >= 0.5 && o.cross_line_px <= o.cross_arm_px / 3))
    return InvalidArgument("axis calibration: cross_line_px must be 0.5 .. cross_arm_px / 3, got " + std::to_string(o.cross_line_px));
  if (!(o.overlap_tolerance_camera_px > 0 && o.overlap_tolerance_camera_px < 5))
    return InvalidArgument("axis calibration: overlap_tolerance_camera_px must be in (0, 5), got " +
                           std::to_string(o.overlap_tolerance_camera_px));
  if (o.max_loop_steps < 1 || o.max_loop_steps > 100)
    return InvalidArgument("axis calibration: max_loop_steps must be 1 .. 100, got " + std::to_string(o.max_loop_steps));
  if (o.camera_window_px < 0) return InvalidArgument("axis calibration: camera_window_px must be >= 0");
  return validate(o.fit);
}

AxisCalibrationRun::AxisCalibrationRun(RigSession& session, const AxisCalibrationOptions& options, int front, int back)
    : session_(session), options_(options), front_(front), back_(back) {
  const RigIo& io = session.io();
  const auto& fs = io.layers.layers[static_cast<size_t>(front)].sampling;
  gain_ = {camera_px_per_tangent_x(io.camera_sampling) / camera_px_per_tangent_x(fs),
           camera_px_per_tangent_y(io.camera_sampling) / camera_px_per_tangent_y(fs)};
  if (session.region()) window_origin_ = {double(session.region()->x), double(session.region()->y)};
  focus_front_d_ = io.layers.layers[static_cast<size_t>(front)].depth_d;
  focus_back_d_ = io.layers.layers[static_cast<size_t>(back)].depth_d;
}

Status AxisCalibrationRun::show_crosses(std::optional<cv::Point2d> front_px, std::optional<cv::Point2d> back_px) {
  const RigIo& io = session_.io();
  std::vector<cv::Mat> layers(io.panels.size());
  auto draw = [&](int layer, cv::Point2d at) -> Status {
    display::CrossPattern p;
    p.size = io.panels[static_cast<size_t>(layer)]->size();
    p.centre = at;
    p.arm_length_px = options_.cross_arm_px;
    p.line_width_px = options_.cross_line_px;
    // Green, the reference channel: the chromatic scale of the others would move the crosses.
    p.colour.channel = display::Channel::kG;
    FRO_ASSIGN_OR_RETURN(layers[static_cast<size_t>(layer)], display::render_cross(p));
    return Status::Ok();
  };
  if (front_px) FRO_RETURN_IF_ERROR(draw(front_, *front_px));
  if (back_px) FRO_RETURN_IF_ERROR(draw(back_, *back_px));
  return session_.show(layers);
}

Result<CrossDetection> AxisCalibrationRun::measure(int layer, cv::Point2d px, std::optional<cv::Point2d> guess,
                                                   double focus_d) {
  if (layer == front_) FRO_RETURN_IF_ERROR(show_crosses(px, std::nullopt));
  else FRO_RETURN_IF_ERROR(show_crosses(std::nullopt, px));
  FRO_RETURN_IF_ERROR(session_.set_focus(focus_d));
  FRO_ASSIGN_OR_RETURN(cv::Mat img, session_.capture_mean(options_.frames_averaged));
  CrossDetectOptions d;
  d.arm_length_px = options_.cross_arm_px * std::min(gain_.x, gain_.y);
  d.line_width_px = std::max(1.0, options_.cross_line_px * std::max(gain_.x, gain_.y)) + 2.0;
  if (guess) d.guess = *guess - window_origin_;
  Result<CrossDetection> c = detect_cross(img, d);
  if (!c.ok())
    return c.status().with_context(std::string(layer == front_ ? "front" : "back") + " cross at panel (" +
                                   std::to_string(px.x) + ", " + std::to_string(px.y) + ")");
  CrossDetection out = *c;
  out.centre += window_origin_;
  return out;
}

Result<AxisCalibrationRun::Depth> AxisCalibrationRun::measure_depth(int layer) {
  const RigIo& io = session_.io();
  const optics::Layer& L = io.layers.layers[static_cast<size_t>(layer)];
  const cv::Point2d centre((L.sampling.width - 1) / 2.0, (L.sampling.height - 1) / 2.0);
  const cv::Point2d cam_centre((io.camera_sampling.width - 1) / 2.0, (io.camera_sampling.height - 1) / 2.0);
  // width^2 = A f^2 + B f + C over the sweep; the vertex -B / 2A is the depth. Twice: around the
  // nominal depth, then around the first estimate over two thirds of the range, so the samples stand
  // symmetric about the vertex (the blur's discretisation, in the sim and in a real lens's aperture,
  // bends the parabola a little, and an off-centre sweep turns that into a bias).
  double centre_d = L.depth_d, half = options_.focus_sweep_d, d = L.depth_d, var = 0;
  for (int pass = 0; pass < 2; ++pass, half *= 2.0 / 3.0) {
    const int n = options_.focus_steps;
    cv::Mat X(n, 3, CV_64F), Y(n, 1, CV_64F);
    for (int i = 0; i < n; ++i) {
      const double f = std::max(0.0, centre_d + half * (2.0 * i / (n - 1) - 1.0));
      FRO_ASSIGN_OR_RETURN(CrossDetection c, measure(layer, centre, cam_centre, f));
      if (!session_.focus_supported()) return FailedPrecondition("the camera's lens cannot focus");
      X.at<double>(i, 0) = f * f, X.at<double>(i, 1) = f, X.at<double>(i, 2) = 1;
      Y.at<double>(i, 0) = c.width_px * c.width_px;
    }
    cv::Mat sol;
    if (!cv::solve(X, Y, sol, cv::DECOMP_SVD)) return FailedPrecondition("focus sweep: no parabola fits the widths");
    const double A = sol.at<double>(0), B = sol.at<double>(1);
    if (!(A > 0)) return FailedPrecondition("focus sweep of layer " + std::to_string(layer) + ": the bars do not sharpen anywhere in the sweep");
    d = -B / (2 * A);
    if (std::abs(d - centre_d) > half)
      return FailedPrecondition("focus sweep of layer " + std::to_string(layer) + ": sharpest at " + std::to_string(d) +
                                " D, outside the sweep around " + std::to_string(centre_d) + " D");
    // The vertex's standard deviation from the residual scatter (delta method on -B / 2A).
    cv::Mat res = X * sol - Y;
    const double s2 = res.dot(res) / std::max(1, n - 3);
    cv::Mat cov = (X.t() * X).inv(cv::DECOMP_SVD) * s2;
    const double gA = B / (2 * A * A), gB = -1 / (2 * A);
    var = gA * gA * cov.at<double>(0, 0) + gB * gB * cov.at<double>(1, 1) + 2 * gA * gB * cov.at<double>(0, 1);
    centre_d = d;
  }
  return Depth{d, std::sqrt(std::max(0.0, var))};
}

Result<cv::Point2d> AxisCalibrationRun::measure_front(cv::Point2d px, std::optional<cv::Point2d> guess) {
  FRO_ASSIGN_OR_RETURN(CrossDetection c, measure(front_, px, guess, focus_front_d_));
  return c.centre;
}
Result<cv::Point2d> AxisCalibrationRun::measure_back(cv::Point2d px, std::optional<cv::Point2d> guess) {
  FRO_ASSIGN_OR_RETURN(CrossDetection c, measure(back_, px, guess, focus_back_d_));
  return c.centre;
}

Result<AlignResult> AutomaticAligner::align(AxisCalibrationRun& run, const AlignRequest& rq) {
  AlignResult r;
  r.front_px = rq.front_start_px;
  const cv::Point2d gain = run.camera_per_front_px();
  double error = 1e300;
  for (int step = 0; step < run.options().max_loop_steps; ++step) {
    FRO_ASSIGN_OR_RETURN(cv::Point2d seen, run.measure_front(r.front_px, rq.back_seen_camera_px));
    const cv::Point2d sep = rq.back_seen_camera_px - seen;
    error = std::hypot(sep.x, sep.y);
    r.steps = step + 1;
    r.overlap_error_camera_px = error;
    if (error < run.options().overlap_tolerance_camera_px) return r;
    r.front_px += cv::Point2d(sep.x / gain.x, sep.y / gain.y);
  }
  // The loop ran out of steps: the last position stands if it is close, else the loop diverges.
  if (error < 10 * run.options().overlap_tolerance_camera_px) return r;
  return FailedPrecondition("axis calibration at stage " + std::to_string(rq.stage_angle_deg) + " deg: the crosses stay " +
                            std::to_string(error) + " camera px apart after " + std::to_string(r.steps) +
                            " steps (is a panel mirrored or the camera upside down?)");
}

Result<AxisCalibrationReport> calibrate_axis(const RigIo& io, const AxisCalibrationOptions& o, FrontCrossAligner& aligner) {
  const auto t0 = std::chrono::steady_clock::now();
  FRO_RETURN_IF_ERROR(validate(io));
  FRO_RETURN_IF_ERROR(validate(o));
  const int n = static_cast<int>(io.layers.layers.size());
  if (n < 2) return FailedPrecondition("axis calibration needs two layers, the rig has " + std::to_string(n));
  int front = o.front_layer, back = o.back_layer;
  if (front < 0 || back < 0) {
    // The nearer layer (more diopters) is the front one.
    int a = 0, b = 1;
    if (io.layers.layers[1].depth_d > io.layers.layers[0].depth_d) std::swap(a, b);
    if (front < 0) front = a;
    if (back < 0) back = (front == b) ? a : b;
  }
  if (front >= n || back >= n || front == back)
    return InvalidArgument("axis calibration: front layer " + std::to_string(front) + " and back layer " +
                           std::to_string(back) + " must be two different layers of " + std::to_string(n));
  AxisGeometry g{io.layers.layers[static_cast<size_t>(front)], io.layers.layers[static_cast<size_t>(back)], io.camera_sampling};
  AxisFitOptions fit_options = o.fit;
  fit_options.initial_axis_distance_mm = io.nominal_axis_distance_mm;
  FRO_RETURN_IF_ERROR(check_observability(o.stage_angles_deg, g, fit_options));

  FRO_ASSIGN_OR_RETURN(RigSession session, RigSession::open(io));
  if (o.camera_window_px > 0) {
    const int w = std::min(o.camera_window_px, io.camera_sampling.width) & ~7;
    const int h = std::min(o.camera_window_px, io.camera_sampling.height) & ~7;
    FRO_RETURN_IF_ERROR(session.set_region(cv::Rect(((io.camera_sampling.width - w) / 2) & ~7,
                                                    ((io.camera_sampling.height - h) / 2) & ~7, w, h)));
  }
  AxisCalibrationRun run(session, o, front, back);
  AxisCalibrationReport rep;
  if (o.measure_depths) {
    FRO_RETURN_IF_ERROR(io.move_stage_to(0.0).with_context("stage to 0 deg"));
    if (o.auto_exposure) {
      FRO_RETURN_IF_ERROR(run.show_crosses(std::nullopt, cv::Point2d((g.back.sampling.width - 1) / 2.0, (g.back.sampling.height - 1) / 2.0)));
      FRO_RETURN_IF_ERROR(auto_expose(session));
    }
    Result<AxisCalibrationRun::Depth> df = run.measure_depth(front);
    Result<AxisCalibrationRun::Depth> db = df.ok() ? run.measure_depth(back) : df;
    if (df.ok() && db.ok()) {
      g.front.depth_d = df->depth_d;
      g.back.depth_d = db->depth_d;
      rep.front_depth_std_d = df->std_d;
      rep.back_depth_std_d = db->std_d;
      rep.depths_from = "focus";
      run.set_focus_depths(g.front.depth_d, g.back.depth_d);
      FRO_RETURN_IF_ERROR(check_observability(o.stage_angles_deg, g, fit_options));
    } else if (session.focus_supported()) {
      return df.ok() ? db.status() : df.status();  // the lens focuses but the sweep failed: say why
    }
  }
  const auto& back_s = g.back.sampling;
  const auto& front_s = g.front.sampling;
  const cv::Point2d cam_centre = centre_px(io.camera_sampling);

  AxisCalibration& cal = rep.calibration;
  cal.method = aligner.method();
  cal.front_layer = front;
  cal.back_layer = back;
  cal.front_depth_d = g.front.depth_d;
  cal.back_depth_d = g.back.depth_d;
  cal.frames_averaged = o.frames_averaged;
  cal.depths_from = rep.depths_from;

  // The front layer's misregistration as the angles go (step 1's correction, refined as we go).
  cv::Point2d layer_offset(0, 0);
  for (size_t i = 0; i < o.stage_angles_deg.size(); ++i) {
    const double angle = o.stage_angles_deg[i];
    FRO_RETURN_IF_ERROR(io.move_stage_to(angle).with_context("stage to " + std::to_string(angle) + " deg"));
    const cv::Point2d back_px(gaze_back_col(g, io.nominal_axis_distance_mm, angle), (back_s.height - 1) / 2.0);
    if (i == 0 && o.auto_exposure && rep.depths_from == "nominal") {
      FRO_RETURN_IF_ERROR(run.show_crosses(std::nullopt, back_px));
      FRO_RETURN_IF_ERROR(auto_expose(session));
    }
    FRO_ASSIGN_OR_RETURN(cv::Point2d back_seen, run.measure_back(back_px, cam_centre));
    AlignRequest rq;
    rq.stage_angle_deg = angle;
    rq.index = static_cast<int>(i);
    rq.count = static_cast<int>(o.stage_angles_deg.size());
    rq.back_px = back_px;
    rq.back_seen_camera_px = back_seen;
    const double predicted =
        predict_front_col(g, {io.nominal_axis_distance_mm, 0.0, 0.0}, AxisModel::kTraced, angle, back_px.x);
    rq.front_start_px = cv::Point2d(predicted, back_px.y * front_s.height / back_s.height) + layer_offset;
    FRO_ASSIGN_OR_RETURN(AlignResult ar, aligner.align(run, rq));
    layer_offset = ar.front_px - cv::Point2d(predicted, back_px.y * front_s.height / back_s.height);
    AxisMeasurement m;
    m.stage_angle_deg = angle;
    m.back_cross_px = {back_px.x, back_px.y};
    m.front_cross_px = {ar.front_px.x, ar.front_px.y};
    m.back_seen_camera_px = {back_seen.x, back_seen.y};
    m.overlap_error_camera_px = ar.overlap_error_camera_px;
    m.loop_steps = ar.steps;
    rep.loop_steps += ar.steps;
    cal.measurements.push_back(m);
  }
  FRO_RETURN_IF_ERROR(session.show(std::vector<cv::Mat>(io.panels.size())));
  FRO_RETURN_IF_ERROR(io.move_stage_to(0.0).with_context("stage back to 0 deg"));
  cal.time_utc = utc_now_iso8601();

  FRO_ASSIGN_OR_RETURN(rep.fit, fit_axis(cal.measurements, g, fit_options));
  cal.traced = rep.fit.traced;
  cal.eq1 = rep.fit.eq1;
  rep.frames = session.frames_grabbed();
  rep.exposure_us = session.exposure_us();
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

}  // namespace fro::calib
