#include "daemon/rig_workbench.h"

#include <algorithm>
#include <chrono>
#include <atomic>
#include <cmath>
#include <filesystem>

#include <opencv2/imgproc.hpp>

#include "calib/axis_calibration.h"
#include "calib/color_calibration.h"
#include "calib/interactive.h"
#include "calib/rig_io.h"
#include "core/atomic_file.h"
#include "core/log.h"
#include "display/patterns.h"
#include "sim/firmware/sim_firmware.h"
#include "sim/rig.h"
#include "solver/adaptive.h"
#include "solver/contrast.h"
#include "solver/metrics.h"
#include "solver/solution_io.h"
#include "tools/plot/plot.h"

namespace fro::daemon {

namespace fs = std::filesystem;

namespace {
// stream.start "patched": layer pixels the blend's changed region grows by (the solved layers carry
// an edge's defocus compensation a few pixels beyond it; fro bench --realtime-patch-margin's default).
constexpr int kStreamPatchMarginPx = 2;

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

nlohmann::json estimate_json(const Estimate& e) { return {{"value", e.value}, {"std", e.std_dev}}; }

nlohmann::json axis_fit_json(const AxisFit& f) {
  return {{"model", f.model},
          {"axis_mm", estimate_json(f.axis_distance_mm)},
          {"stage_offset_deg", estimate_json(f.stage_offset_deg)},
          {"layer_offset_px", estimate_json(f.layer_offset_px)},
          {"residual_rms_px", f.residual_rms_px},
          {"max_abs_residual_px", f.max_abs_residual_px},
          {"converged", f.converged}};
}

// Converts the calibration file's per-colour result into the display's correction.
display::ColorAlignment to_display_alignment(const ColorCalibration& color) {
  display::ColorAlignment a;
  for (const auto& layer : color.layers) {
    display::LayerAlignment la;
    for (size_t c = 0; c < 3; ++c) {
      la.channels[c].scale = {layer.channels[c].scale[0], layer.channels[c].scale[1]};
      la.channels[c].offset = {layer.channels[c].offset_px[0], layer.channels[c].offset_px[1]};
    }
    a.layers.push_back(la);
  }
  return a;
}

Result<calib::Key> key_of(const AxisKeyRequest& k) {
  if (k.key == "left") return k.coarse ? calib::Key::kShiftLeft : calib::Key::kLeft;
  if (k.key == "right") return k.coarse ? calib::Key::kShiftRight : calib::Key::kRight;
  if (k.key == "up") return k.coarse ? calib::Key::kShiftUp : calib::Key::kUp;
  if (k.key == "down") return k.coarse ? calib::Key::kShiftDown : calib::Key::kDown;
  if (k.key == "toggle") return calib::Key::kToggleStep;
  if (k.key == "enter") return calib::Key::kEnter;
  if (k.key == "esc") return calib::Key::kAbort;
  return InvalidArgument("axis_key.key: unknown key '" + k.key + "'");
}

// A grey copy shifted by `dx` pixels with wrap-around: the animated scene's motion.
cv::Mat shifted(const cv::Mat& image, int dx) {
  if (dx == 0) return image.clone();
  const int w = image.cols;
  dx = ((dx % w) + w) % w;
  cv::Mat out(image.size(), image.type());
  image(cv::Rect(0, 0, w - dx, image.rows)).copyTo(out(cv::Rect(dx, 0, w - dx, image.rows)));
  image(cv::Rect(w - dx, 0, dx, image.rows)).copyTo(out(cv::Rect(0, 0, dx, image.rows)));
  return out;
}

// The rig camera as a calibration job sees it: every grab first checks the job's cancel flag, so a
// cancel (or SIGTERM) stops a calibration within one frame, not at the end of an angle's loop.
class CancellableCamera final : public capture::Camera {
 public:
  CancellableCamera(capture::Camera& inner, const JobContext& job, std::string what) : inner_(inner), job_(job), what_(std::move(what)) {}
  Status configure(const capture::CameraSettings& s) override { return inner_.configure(s); }
  capture::CameraInfo info() const override { return inner_.info(); }
  Status start() override { return inner_.start(); }
  Status trigger() override { return inner_.trigger(); }
  Result<capture::Frame> grab(std::chrono::milliseconds timeout) override {
    if (job_.cancelled()) return job_.cancelled_status(what_);
    return inner_.grab(timeout);
  }
  Status stop() override { return inner_.stop(); }
  capture::CaptureStats stats() const override { return inner_.stats(); }

 private:
  capture::Camera& inner_;
  const JobContext& job_;
  std::string what_;
};

}  // namespace

cv::Mat builtin_picture(cv::Size size) {
  cv::Mat img(size, CV_32FC3, cv::Scalar::all(0.15));
  const int w = size.width, h = size.height;
  // Vertical bars whose period halves across the picture: contrast at several frequencies.
  for (int x = 0; x < w; ++x) {
    const double t = static_cast<double>(x) / w;
    const double period_px = 32.0 * std::pow(0.5, 3.0 * t);
    const float v = std::sin(2.0 * M_PI * x / period_px) > 0 ? 0.9f : 0.1f;
    for (int y = h / 3; y < 2 * h / 3; ++y) img.at<cv::Vec3f>(y, x) = {v, v, v};
  }
  // Colour patches and discs above and below (the chromatic alignment shows on their edges).
  const cv::Scalar colours[] = {{0.9, 0.2, 0.2}, {0.2, 0.9, 0.2}, {0.2, 0.2, 0.9}, {0.9, 0.9, 0.2}, {0.2, 0.9, 0.9}, {0.9, 0.2, 0.9}};
  for (int i = 0; i < 6; ++i) {
    const int cx = (2 * i + 1) * w / 12;
    cv::circle(img, {cx, h / 6}, h / 10, colours[i], cv::FILLED, cv::LINE_AA);
    cv::rectangle(img, cv::Rect(cx - h / 10, 5 * h / 6 - h / 12, h / 5, h / 6), colours[5 - i], cv::FILLED);
  }
  cv::putText(img, "FRO", {w / 2 - h / 5, h / 3 - 4}, cv::FONT_HERSHEY_SIMPLEX, h / 220.0, cv::Scalar::all(0.95), 2, cv::LINE_AA);
  return img;
}

RigWorkbench::RigWorkbench(std::unique_ptr<rig::Rig> rig) : rig_(std::move(rig)) {}
RigWorkbench::~RigWorkbench() = default;

Result<std::unique_ptr<RigWorkbench>> RigWorkbench::create(const rig::RigConfig& config) {
  FRO_ASSIGN_OR_RETURN(std::unique_ptr<rig::Rig> rig, rig::Rig::open(config));
  std::unique_ptr<RigWorkbench> bench(new RigWorkbench(std::move(rig)));
  FRO_ASSIGN_OR_RETURN(display::OutputPipeline pipeline, display::OutputPipeline::create(bench->rig_->output_options()));
  bench->output_ = std::make_unique<display::OutputPipeline>(std::move(pipeline));
  // A calibration file from an earlier session is used as it is; a missing one is not an error.
  if (!config.calibration_file.empty()) {
    Result<CalibrationFile> file = read_calibration_file(config.calibration_file);
    if (file.ok()) {
      if (file->color) FRO_RETURN_IF_ERROR(bench->apply_alignment(*file->color).with_context(config.calibration_file));
      bench->calibration_summary_["file"] = config.calibration_file;
      bench->calibration_summary_["loaded_axis"] = file->axis.has_value();
      bench->calibration_summary_["loaded_color"] = file->color.has_value();
    } else if (file.status().code() != ErrorCode::kNotFound) {
      return file.status().with_context("calibration file");
    }
  }
  return bench;
}

nlohmann::json RigWorkbench::describe() const {
  nlohmann::json j = rig_->describe();
  std::lock_guard lock(info_mutex_);
  j["scene"] = scene_name_;
  nlohmann::json solved = nlohmann::json::array();
  for (const auto& [m, s] : solved_) solved.push_back(m);
  j["solved"] = solved;
  j["calibration"] = calibration_summary_;
  if (!stage_cache_.is_null()) j["stage"] = stage_cache_;
  return j;
}

Status RigWorkbench::check_devices() {
  std::unique_lock lock(rig_mutex_, std::try_to_lock);
  if (!lock.owns_lock()) return Status::Ok();  // busy: the work in progress meets any fault itself
  if (auto* cable = rig_->sim_camera_cable(); cable && !cable->plugged())
    return Disconnected("camera " + rig_->config().camera.uri + ": the device went away");
  if (rig_->has_stage()) {
    if (rig_->sim_firmware() && !rig_->sim_firmware()->plugged())
      return Disconnected("stage " + rig_->config().stage.uri + ": the device went away");
    Result<firmware::StageStatus> s = rig_->stage()->status();
    if (!s.ok()) return s.status().with_context("stage " + rig_->config().stage.uri);
    std::lock_guard info(info_mutex_);
    stage_cache_ = {{"position_deg", s->position_deg}, {"homed", s->homed}, {"moving", s->moving},
                    {"faults", firmware::fault_names(s->faults)}};
  }
  return Status::Ok();
}

Status RigWorkbench::reconnect() {
  std::lock_guard lock(rig_mutex_);
  if (auto* cable = rig_->sim_camera_cable(); cable && !cable->plugged())
    return Disconnected("camera " + rig_->config().camera.uri + ": still gone");
  if (rig_->has_stage()) {
    if (rig_->sim_firmware() && !rig_->sim_firmware()->plugged()) return Disconnected("stage: still gone");
    FRO_RETURN_IF_ERROR(rig_->reopen_stage());
  }
  return Status::Ok();
}

Result<nlohmann::json> RigWorkbench::load_scene(const LoadSceneRequest& request) {
  std::shared_ptr<solver::Scene> scene;
  const auto& layers = rig_->config().layers;
  if (request.path.rfind("builtin:", 0) == 0) {
    if (request.path != "builtin:fig4")
      return NotFound("load_scene.path: unknown builtin scene '" + request.path + "' (known: builtin:fig4)");
    // The paper's Fig. 4 case: one picture floated between the layers (dioptric midpoint).
    double lo = layers.front().depth_d, hi = lo;
    for (const auto& l : layers) {
      lo = std::min(lo, l.depth_d);
      hi = std::max(hi, l.depth_d);
    }
    scene = std::make_shared<solver::Scene>(solver::Scene::single_plane(builtin_picture({layers[0].width_px, layers[0].height_px}), 0.5 * (lo + hi)));
    scene->source = request.path;
  } else {
    Result<solver::Scene> loaded = solver::load_scene(request.path);
    if (!loaded.ok()) return loaded.status();
    scene = std::make_shared<solver::Scene>(std::move(*loaded));
  }
  FRO_RETURN_IF_ERROR(solver::validate(*scene).with_context(request.path));
  nlohmann::json planes = nlohmann::json::array();
  for (const auto& p : scene->planes) planes.push_back({{"depth_d", p.depth_d}, {"size", {p.color.cols, p.color.rows}}});
  std::lock_guard lock(info_mutex_);
  scene_ = scene;
  scene_name_ = request.path;
  solved_.clear();
  last_method_.clear();
  return nlohmann::json{{"path", request.path}, {"planes", planes}, {"channels", scene->channels()}};
}

solver::ProblemSpec RigWorkbench::problem_spec(const std::string& weights) const {
  const rig::RigConfig& c = rig_->config();
  solver::ProblemSpec spec;
  spec.stack = c.layer_stack();
  spec.eye = c.eye_model();
  spec.retina = c.retina();
  spec.gazes.clear();
  for (double g : c.solver.gazes_deg) spec.gazes.push_back({g, 0.0});
  spec.focal_depths_d = c.solver.focus_d;
  spec.pupil_samples = c.eye.pupil_samples;
  Result<solver::WeightKind> w = solver::parse_weight_kind(weights);
  if (w.ok()) spec.weights = *w;
  return spec;
}

Result<solver::SolveOptions> RigWorkbench::solve_options(const SolveRequest& request, const rig::SolverConfig& preset) const {
  solver::SolveOptions o;
  FRO_ASSIGN_OR_RETURN(o.method, solver::parse_method(request.method));
  FRO_ASSIGN_OR_RETURN(o.model, solver::parse_model_kind(request.model.empty() ? preset.model : request.model));
  FRO_ASSIGN_OR_RETURN(o.solver, solver::parse_solver_kind(preset.solver));
  o.iterations = request.iterations > 0 ? request.iterations : preset.iterations;
  // Lossless (the full solve's layers; SolveOptions::skip_empty): SART with the fast model leaves
  // the dark rows of a black surround out of its products; other solves say why they can't.
  o.skip_empty = true;
  FRO_RETURN_IF_ERROR(solver::validate(o));
  return o;
}

Result<nlohmann::json> RigWorkbench::solve(const SolveRequest& request, JobContext& job) {
  std::shared_ptr<const solver::Scene> scene;
  {
    std::lock_guard lock(info_mutex_);
    scene = scene_;
  }
  if (!scene) return FailedPrecondition("solve: no scene loaded (send load_scene first)");
  const rig::SolverConfig preset = request.preset.empty() ? rig_->config().solver : rig::solver_preset(rig_->config().solver, request.preset);
  const std::string weights = request.weights.empty() ? preset.weights : request.weights;
  solver::ProblemSpec spec = problem_spec(weights);
  FRO_ASSIGN_OR_RETURN(solver::SolveOptions options, solve_options(request, preset));
  // The solver polls its cancel hook once per iteration and channel: that is also the progress.
  const int channels = scene->channels();
  const double total = static_cast<double>(options.iterations) * channels;
  int polls = 0;
  options.cancel = [&] {
    ++polls;
    job.progress(std::min(0.99, polls / total), request.method + ": iteration " + std::to_string(polls) + " of " +
                                                    std::to_string(static_cast<int>(total)));
    return job.cancelled();
  };
  job.progress(0, request.method + ": building the model and the targets");
  Result<solver::SolveResult> result = solver::solve(*scene, spec, options);
  if (!result.ok()) return result.status().with_context("solve " + request.method);
  const solver::SolveSummary& s = result->summary;
  if (s.termination == solver::Termination::kCancelled) return job.cancelled_status("solve " + request.method);
  nlohmann::json summary = {{"method", s.method},
                            {"model", s.model},
                            {"solver", s.solver},
                            {"start", s.start},
                            {"weights", weights},
                            {"termination", solver::to_string(s.termination)},
                            {"iterations", s.iterations},
                            {"channels", s.channels},
                            {"rows", s.rows},
                            {"cols", s.cols},
                            {"views", s.views},
                            {"focal_depths_d", s.focal_depths_d},
                            {"residual_history", s.residual_history},
                            {"residual", s.residual_history.empty() ? 0.0 : s.residual_history.back()},
                            {"setup_s", s.setup_s},
                            {"solve_s", s.solve_s},
                            {"time_s", s.time_s},
                            {"memory_estimate_mb", static_cast<double>(s.memory.total()) / (1 << 20)}};
  solver::add_block_fields(s, summary);  // skip_empty: whether the solve left the dark rows out
  if (request.evaluate) {
    job.progress(0.99, request.method + ": metrics");
    Result<solver::MetricsReport> m = solver::evaluate_layers(result->layers, *scene, spec, request.evaluate_pupil_samples);
    if (!m.ok()) return m.status().with_context("solve " + request.method + ": metrics");
    nlohmann::json per_gaze = nlohmann::json::array();
    for (const auto& g : m->per_gaze)
      per_gaze.push_back({{"gaze_deg", g.gaze.theta_x_deg}, {"psnr_db", g.psnr_db}, {"fpsnr_db", g.fpsnr_db},
                          {"fpsnr_central_db", g.fpsnr_central_db}, {"ssim", g.ssim}, {"fssim", g.fssim}});
    summary["metrics"] = {{"per_gaze", per_gaze}, {"worst_gaze_fpsnr_db", m->worst_gaze_fpsnr_db}, {"mean_fpsnr_db", m->mean_fpsnr_db},
                          {"pupil_samples", m->pupil_samples}};
    nlohmann::json curves = nlohmann::json::array();
    solver::ContrastOptions co;
    co.focus_step_d = 0.1;
    co.pupil_samples = request.evaluate_pupil_samples;
    const double max_gaze = *std::max_element(rig_->config().solver.gazes_deg.begin(), rig_->config().solver.gazes_deg.end());
    for (double g : {0.0, max_gaze}) {
      if (job.cancelled()) return job.cancelled_status("solve " + request.method);
      Result<solver::ContrastCurve> cc = solver::contrast_curve(result->layers, *scene, spec, {g, 0.0}, co);
      if (!cc.ok()) return cc.status().with_context("solve " + request.method + ": contrast at gaze " + std::to_string(g));
      curves.push_back({{"gaze_deg", g}, {"target_depth_d", cc->target_depth_d}, {"focus_d", cc->focus_d}, {"ratio", cc->ratio},
                        {"peak_d", cc->peak_d}, {"peak_ratio", cc->peak_ratio}});
      if (g == max_gaze) break;
    }
    summary["contrast"] = curves;
  }
  if (!request.out_dir.empty()) {
    const std::string dir = (fs::path(request.out_dir) / request.method).string();
    FRO_RETURN_IF_ERROR(make_folder(dir, "solve.out_dir"));
    FRO_RETURN_IF_ERROR(solver::write_layers(dir, result->layers));
    nlohmann::json solution = {{"problem", solver::to_json(spec)}, {"summary", summary}, {"scene", scene->source}};
    FRO_RETURN_IF_ERROR(solver::write_solution_json(dir, solution));
    summary["out_dir"] = dir;
  }
  std::lock_guard lock(info_mutex_);
  solved_[request.method] = {result->layers, summary};
  last_method_ = request.method;
  return summary;
}

Status RigWorkbench::present_layers(const std::vector<cv::Mat>& layers) {
  std::vector<cv::Mat> encoded;
  FRO_RETURN_IF_ERROR(output_->process_frame(layers, frame_index_++, encoded));
  Result<display::PresentInfo> shown = rig_->panels().present(encoded);
  return shown.ok() ? Status::Ok() : shown.status();
}

Result<nlohmann::json> RigWorkbench::show(const ShowRequest& request) {
  std::vector<cv::Mat> layers;
  std::string what = request.what;
  if (request.what == "solution") {
    std::lock_guard lock(info_mutex_);
    const std::string method = request.method.empty() ? last_method_ : request.method;
    auto it = solved_.find(method);
    if (it == solved_.end())
      return FailedPrecondition("show: no solution" + (method.empty() ? std::string() : " for '" + method + "'") + " (solve first)");
    layers = it->second.layers;
    what += " " + method;
  } else {
    for (const auto& l : rig_->config().layers) {
      const cv::Size size(l.width_px, l.height_px);
      Result<cv::Mat> img = cv::Mat(size, CV_32FC3, cv::Scalar::all(0));
      if (request.what == "pattern" && request.pattern == "cross") {
        display::CrossPattern p;
        p.size = size;
        p.centre = {(size.width - 1) / 2.0, (size.height - 1) / 2.0};
        img = display::render_cross(p);
      } else if (request.what == "pattern" && request.pattern == "dots") {
        display::DotGridPattern p;
        p.size = size;
        img = display::render_dot_grid(p);
      } else if (request.what == "pattern") {
        img = cv::Mat(size, CV_32FC3, cv::Scalar::all(0.5));
      }
      if (!img.ok()) return img.status();
      layers.push_back(*img);
    }
    if (request.what == "pattern") what += " " + request.pattern;
  }
  std::lock_guard lock(rig_mutex_);
  FRO_RETURN_IF_ERROR(present_layers(layers));
  return nlohmann::json{{"shown", what}};
}

Status RigWorkbench::apply_alignment(const ColorCalibration& color) {
  display::ColorAlignment a = to_display_alignment(color);
  if (a.layers.size() != rig_->config().layers.size())
    return FailedPrecondition("colour calibration has " + std::to_string(a.layers.size()) + " layers, the rig " +
                              std::to_string(rig_->config().layers.size()));
  return output_->set_alignment(a);
}

Status RigWorkbench::save_calibration(const std::function<void(CalibrationFile&)>& update) {
  const std::string& path = rig_->config().calibration_file;
  if (path.empty()) return Status::Ok();  // the config keeps no calibration file
  CalibrationFile file;
  Result<CalibrationFile> old = read_calibration_file(path);
  if (old.ok()) file = *old;
  else if (old.status().code() != ErrorCode::kNotFound) return old.status().with_context("calibration file");
  file.rig_id = rig_->config().rig_id;
  update(file);
  return write_calibration_file(path, file);
}

calib::RigIo RigWorkbench::job_rig_io(JobContext& job, const std::string& what, int total_moves,
                                      std::unique_ptr<capture::Camera>& camera_holder) {
  calib::RigIo io = rig_->rig_io();
  camera_holder = std::make_unique<CancellableCamera>(*io.camera, job, what);
  io.camera = camera_holder.get();
  auto move = io.move_stage_to;
  auto moves = std::make_shared<int>(0);
  // Each stage move is a step of the procedure: report it, and stop there when cancelled (the
  // calibration then returns the Cancelled status and writes nothing).
  io.move_stage_to = [move, moves, total_moves, what, &job](double deg) -> Status {
    if (job.cancelled()) return job.cancelled_status(what);
    ++*moves;
    char msg[96];
    std::snprintf(msg, sizeof msg, "%s: stage to %.2f deg (%d of %d)", what.c_str(), deg, *moves, total_moves);
    job.progress(static_cast<double>(*moves - 1) / std::max(1, total_moves), msg);
    return move(deg);
  };
  return io;
}

Result<nlohmann::json> RigWorkbench::calibrate_axis(const CalibrateAxisRequest& request, JobContext& job) {
  std::lock_guard lock(rig_mutex_);
  calib::AxisCalibrationOptions options;
  if (!request.angles_deg.empty()) options.stage_angles_deg = request.angles_deg;
  std::unique_ptr<capture::Camera> camera;
  calib::RigIo io = job_rig_io(job, "calibrate_axis", static_cast<int>(options.stage_angles_deg.size()), camera);
  calib::AutomaticAligner automatic;
  std::unique_ptr<calib::InteractiveAligner> interactive;
  if (request.interactive) {
    {
      std::lock_guard k(keys_mutex_);
      keys_.clear();
      interactive_running_ = true;
    }
    auto key_source = [this, &job]() -> Result<calib::Key> {
      std::unique_lock k(keys_mutex_);
      for (;;) {
        if (job.cancelled()) return calib::Key::kAbort;
        if (!keys_.empty()) {
          AxisKeyRequest key = keys_.front();
          keys_.pop_front();
          return key_of(key);
        }
        keys_cv_.wait_for(k, std::chrono::milliseconds(100));
      }
    };
    auto status_sink = [&job](const std::string& line) { job.prompt(line); };
    interactive = std::make_unique<calib::InteractiveAligner>(key_source, status_sink);
  }
  Result<calib::AxisCalibrationReport> report =
      calib::calibrate_axis(io, options, request.interactive ? static_cast<calib::FrontCrossAligner&>(*interactive) : automatic);
  {
    std::lock_guard k(keys_mutex_);
    interactive_running_ = false;
  }
  if (job.cancelled()) return job.cancelled_status("calibrate_axis");
  if (!report.ok()) return report.status().with_context("calibrate_axis");
  FRO_RETURN_IF_ERROR(save_calibration([&](CalibrationFile& f) { f.axis = report->calibration; }));
  nlohmann::json measurements = nlohmann::json::array();
  for (const auto& m : report->calibration.measurements)
    measurements.push_back({{"stage_angle_deg", m.stage_angle_deg}, {"front_cross_px", m.front_cross_px}, {"back_cross_px", m.back_cross_px},
                            {"overlap_error_camera_px", m.overlap_error_camera_px}, {"loop_steps", m.loop_steps}});
  nlohmann::json out = {{"method", report->calibration.method},
                        {"traced", axis_fit_json(report->fit.traced)},
                        {"eq1", axis_fit_json(report->fit.eq1)},
                        {"residuals_traced_px", report->fit.residuals_traced_px},
                        {"residuals_eq1_px", report->fit.residuals_eq1_px},
                        {"noise_px", report->fit.noise_px},
                        {"measurements", measurements},
                        {"seconds", report->seconds},
                        {"frames", report->frames},
                        {"loop_steps", report->loop_steps},
                        {"calibration_file", rig_->config().calibration_file}};
  std::lock_guard info(info_mutex_);
  calibration_summary_["axis_mm"] = report->fit.traced.axis_distance_mm.value;
  calibration_summary_["axis_std_mm"] = report->fit.traced.axis_distance_mm.std_dev;
  return out;
}

Status RigWorkbench::axis_key(const AxisKeyRequest& request) {
  FRO_RETURN_IF_ERROR(key_of(request).status());
  std::lock_guard k(keys_mutex_);
  if (!interactive_running_) return FailedPrecondition("axis_key: no interactive axis calibration is running");
  if (keys_.size() >= 64) return ResourceExhausted("axis_key: 64 keys are waiting already");
  keys_.push_back(request);
  keys_cv_.notify_all();
  return Status::Ok();
}

Result<nlohmann::json> RigWorkbench::calibrate_color(const CalibrateColorRequest& request, JobContext& job) {
  std::lock_guard lock(rig_mutex_);
  calib::ColorCalibrationOptions options;
  if (request.frames_averaged > 0) options.frames_averaged = request.frames_averaged;
  std::unique_ptr<capture::Camera> camera;
  calib::RigIo io = job_rig_io(job, "calibrate_color", 1, camera);
  job.progress(0.05, "calibrate_color: dot grids per layer and colour");
  Result<calib::ColorCalibrationReport> report = calib::calibrate_color(io, options);
  if (job.cancelled()) return job.cancelled_status("calibrate_color");
  if (!report.ok()) return report.status().with_context("calibrate_color");
  FRO_RETURN_IF_ERROR(apply_alignment(report->calibration));
  FRO_RETURN_IF_ERROR(save_calibration([&](CalibrationFile& f) { f.color = report->calibration; }));
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : report->calibration.layers) {
    nlohmann::json channels = nlohmann::json::object();
    for (size_t c = 0; c < 3; ++c) {
      const auto& a = l.channels[c];
      channels[kChannelNames[c]] = {{"magnification", a.magnification}, {"magnification_std", a.magnification_std},
                                    {"shift_px", a.shift_px}, {"shift_std_px", a.shift_std_px}};
    }
    layers.push_back(channels);
  }
  nlohmann::json out = {{"residual_rms_before_px", report->fit.residual_rms_before_px},
                        {"residual_rms_after_px", report->fit.residual_rms_after_px},
                        {"fringe_rms_measured_px", report->fringe_rms_measured_px},
                        {"observations", report->fit.observations},
                        {"outliers", report->fit.outliers},
                        {"dots_missing", report->dots_missing},
                        {"dots_spurious", report->dots_spurious},
                        {"layers", layers},
                        {"seconds", report->seconds},
                        {"frames", report->frames},
                        {"calibration_file", rig_->config().calibration_file}};
  std::lock_guard info(info_mutex_);
  calibration_summary_["color_residual_rms_after_px"] = report->fit.residual_rms_after_px;
  return out;
}

Result<nlohmann::json> RigWorkbench::sweep(const SweepRequest& request, JobContext& job) {
  std::map<std::string, std::vector<cv::Mat>> methods;
  {
    std::lock_guard lock(info_mutex_);
    if (request.methods.empty()) {
      for (const auto& [m, s] : solved_) methods[m] = s.layers;
    } else {
      for (const auto& m : request.methods) {
        auto it = solved_.find(m);
        if (it == solved_.end()) return FailedPrecondition("sweep.methods: '" + m + "' has not been solved");
        methods[m] = it->second.layers;
      }
    }
  }
  if (methods.empty()) return FailedPrecondition("sweep: nothing solved to show (solve first)");
  std::vector<double> focus = request.focus_d;
  if (focus.empty())
    for (const auto& l : rig_->config().layers) focus.push_back(l.depth_d);

  std::lock_guard lock(rig_mutex_);
  const int total = static_cast<int>(methods.size() * request.angles_deg.size() * focus.size());
  calib::RigIo io = rig_->rig_io();
  FRO_ASSIGN_OR_RETURN(calib::RigSession session, calib::RigSession::open(io));
  FRO_RETURN_IF_ERROR(make_folder(request.out_dir, "sweep.out_dir"));
  nlohmann::json captures = nlohmann::json::array();
  const auto t0 = Clock::now();
  int done = 0;
  double exposure_us = 0;
  for (const auto& [method, layers] : methods) {
    FRO_RETURN_IF_ERROR(present_layers(layers).with_context("sweep: showing " + method));
    for (double angle : request.angles_deg) {
      if (job.cancelled()) return job.cancelled_status("sweep");
      FRO_RETURN_IF_ERROR(io.move_stage_to(angle).with_context("sweep: stage to " + std::to_string(angle) + " deg"));
      for (double f : focus) {
        if (job.cancelled()) return job.cancelled_status("sweep");
        FRO_RETURN_IF_ERROR(session.set_focus(f));
        if (exposure_us == 0) {
          // One exposure for the whole sweep (set on the first shot), so the photographs compare.
          FRO_RETURN_IF_ERROR(calib::auto_expose(session, 0.8, 1));
          exposure_us = session.exposure_us();
        }
        FRO_ASSIGN_OR_RETURN(cv::Mat image, session.capture_mean(1));
        char name[128];
        std::snprintf(name, sizeof name, "%s_angle%+05.1f_focus%.2f.png", method.c_str(), angle, f);
        cv::Mat out8;
        image.convertTo(out8, CV_8U, 255.0);
        FRO_RETURN_IF_ERROR(plot::write_png((fs::path(request.out_dir) / name).string(), out8));
        // A contrast figure from the photograph itself: the standard deviation of the Laplacian in
        // the central window, which peaks where the camera sees the sharpest picture.
        const cv::Rect centre(image.cols / 4, image.rows / 4, image.cols / 2, image.rows / 2);
        cv::Mat lap;
        cv::Laplacian(image(centre), lap, CV_32F);
        cv::Scalar mean, stddev;
        cv::meanStdDev(lap, mean, stddev);
        captures.push_back({{"method", method}, {"angle_deg", angle}, {"focus_d", f}, {"file", name}, {"sharpness", stddev[0]},
                            {"mean_level", cv::mean(image)[0]}});
        ++done;
        job.progress(static_cast<double>(done) / total, "sweep: " + std::string(name));
      }
    }
  }
  nlohmann::json index = {{"captures", captures}, {"exposure_us", exposure_us}, {"seconds", seconds_since(t0)},
                          {"angles_deg", request.angles_deg}, {"focus_d", focus}};
  FRO_RETURN_IF_ERROR(write_file_atomic((fs::path(request.out_dir) / "sweep.json").string(), index.dump(2)));
  index["out_dir"] = request.out_dir;
  return index;
}

Result<nlohmann::json> RigWorkbench::stage_status() {
  if (!rig_->has_stage()) return FailedPrecondition("stage: the rig config names no stage");
  std::unique_lock lock(rig_mutex_, std::try_to_lock);
  if (!lock.owns_lock()) {
    // The stage is busy with a job: answer from the last reading rather than wait.
    std::lock_guard info(info_mutex_);
    nlohmann::json cached = stage_cache_.is_null() ? nlohmann::json::object() : stage_cache_;
    cached["cached"] = true;
    return cached;
  }
  Result<firmware::StageStatus> s = rig_->stage()->status();
  if (!s.ok()) return s.status().with_context("stage " + rig_->config().stage.uri);
  nlohmann::json j = {{"position_deg", s->position_deg}, {"target_deg", s->target_deg}, {"moving", s->moving},
                      {"homed", s->homed}, {"faults", firmware::fault_names(s->faults)}, {"cached", false}};
  std::lock_guard info(info_mutex_);
  stage_cache_ = j;
  return j;
}

Result<nlohmann::json> RigWorkbench::stage_motion(const StageRequest& request, JobContext& job) {
  if (!rig_->has_stage()) return FailedPrecondition("stage: the rig config names no stage");
  std::lock_guard lock(rig_mutex_);
  firmware::RigDevice& dev = *rig_->stage();
  Result<firmware::RigDevice::StartedMove> started = InternalError("stage: no motion");
  if (request.action == "home") started = dev.start_home();
  else if (request.action == "move") started = dev.start_move_to(request.angle_deg);
  else if (request.action == "move_by") started = dev.start_move_by(request.angle_deg);
  else if (request.action == "stop") {
    Result<firmware::StageStatus> s = dev.stop();
    if (!s.ok()) return s.status();
    return nlohmann::json{{"action", "stop"}, {"position_deg", s->position_deg}};
  }
  if (!started.ok()) return started.status().with_context("stage " + request.action);
  job.progress(0, "stage " + request.action + " to " + std::to_string(started->target_deg) + " deg");
  // Waiting is done in the device's own loop; a cancel stops the stage (decelerating) afterwards.
  Result<firmware::MoveReport> report = dev.wait_for_move(*started);
  if (!report.ok()) return report.status().with_context("stage " + request.action);
  return nlohmann::json{{"action", request.action}, {"start_deg", report->start_deg}, {"target_deg", report->target_deg},
                        {"end_deg", report->end_deg}, {"duration_s", report->duration_s}};
}

Result<StreamSetup> RigWorkbench::stream(const StreamStartRequest& request) {
  std::shared_ptr<const solver::Scene> still;
  {
    std::lock_guard lock(info_mutex_);
    still = scene_;
  }
  std::vector<std::shared_ptr<const solver::Scene>> sequence;
  if (request.source == "sequence") {
    std::vector<std::string> files;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(request.sequence_dir, ec))
      if (e.path().extension() == ".json") files.push_back(e.path().string());
    if (ec) return NotFound("stream_start.sequence_dir: cannot read " + request.sequence_dir + ": " + ec.message());
    std::sort(files.begin(), files.end());
    if (files.empty()) return NotFound("stream_start.sequence_dir: no scene files (*.json) in " + request.sequence_dir);
    for (const auto& f : files) {
      FRO_ASSIGN_OR_RETURN(solver::Scene s, solver::load_scene(f));
      sequence.push_back(std::make_shared<solver::Scene>(std::move(s)));
    }
  } else if (!still) {
    return FailedPrecondition("stream_start: no scene loaded (send load_scene first)");
  }
  const rig::RigConfig& c = rig_->config();
  solver::ProblemSpec spec = problem_spec(c.solver.weights);
  // Streaming solves the real-time problem of the config's stream section (a coarser retina and
  // fewer views than an offline solve: the paper's real-time figure is 700 x 350 on a GPU).
  spec.retina = {c.stream.retina_width_px, c.stream.retina_height_px, c.eye.retina_fov_x_deg, c.eye.retina_fov_y_deg};
  spec.gazes.clear();
  for (double g : c.stream.gazes_deg) spec.gazes.push_back({g, 0.0});
  spec.focal_depths_d = c.stream.focus_d;
  spec.pupil_samples = c.stream.pupil_samples;
  SolveRequest sr;
  sr.method = c.solver.method;
  FRO_ASSIGN_OR_RETURN(solver::SolveOptions options, solve_options(sr, rig::solver_preset(c.solver, "realtime")));
  options.start = solver::StartKind::kAuto;
  FRO_ASSIGN_OR_RETURN(options.targets, solver::parse_target_kind(c.stream.targets));
  if (c.stream.iterations > 0) options.iterations = c.stream.iterations;
  auto stopping = std::make_shared<std::atomic<bool>>(false);
  options.cancel = [stopping] { return stopping->load(); };
  FRO_ASSIGN_OR_RETURN(std::unique_ptr<solver::Solver> built, solver::Solver::create(spec, options));
  std::shared_ptr<solver::Solver> solver(std::move(built));

  StreamSetup setup;
  setup.options.source_fps = request.fps > 0 ? request.fps : c.stream.fps;
  setup.options.display_fps = setup.options.source_fps;
  setup.options.queue_depth = static_cast<size_t>(c.stream.queue_depth);
  setup.options.duration_s = request.duration_s;
  const std::string source = request.source;
  const double fps = setup.options.source_fps;
  // Scene frames: the still scene, its picture drifting sideways (animated), or the files in turn.
  setup.stages.source = [still, sequence, source, fps](StreamFrame& f) -> Status {
    if (source == "sequence") {
      f.scene = sequence[f.index % sequence.size()];
    } else if (source == "animated") {
      auto moved = std::make_shared<solver::Scene>(*still);
      const int dx = static_cast<int>(std::lround(20.0 * f.index / fps));  // 20 px per second
      for (auto& p : moved->planes) {
        p.color = shifted(p.color, dx);
        if (!p.alpha.empty()) p.alpha = shifted(p.alpha, dx);
      }
      f.scene = std::shared_ptr<const solver::Scene>(moved);
    } else {
      f.scene = still;
    }
    return Status::Ok();
  };
  // The solver renders the target retinal images inside its solve (the stages may run on different
  // threads, and Solver::render_targets holds its targets for the very next solve of the same
  // solver), so this stage checks the frame's scene and hands it on as the targets' source.
  setup.stages.targets = [](StreamFrame& f) -> Status {
    auto scene = std::any_cast<std::shared_ptr<const solver::Scene>>(f.scene);
    FRO_RETURN_IF_ERROR(solver::validate(*scene));
    f.targets = scene;
    return Status::Ok();
  };
  // stream.start: "previous" warm-starts from the last solved frame; "blend" (no warm layers: the
  // options' auto start) starts every frame from its own blend, so a moving object leaves no ghost;
  // "auto" warm-starts only while the scene is the last solved frame's, pixel for pixel; "patched"
  // starts a changed frame from the last solved layers with its own blend where the blend changed
  // (solver::patched_warm_start: no ghost) and updates only what the changed rows see
  // (SolveOptions::skip_unchanged), and solves an unchanged frame in full from the last layers, as
  // auto does (docs/DAEMON.md, "The streaming pipeline", has the figures).
  const std::string start = c.stream.start;
  // patched: the blend of the last solved frame's scene, kept by the solve stage (one thread).
  struct LastBlend {
    std::shared_ptr<const solver::Scene> scene;
    std::vector<cv::Mat> blend;
  };
  auto last_blend = std::make_shared<LastBlend>();
  const optics::LayerStack stack = spec.stack;
  setup.stages.solve = [solver, start, last_blend, stack](StreamFrame& f, const StreamFrame* previous) -> Status {
    auto scene = std::any_cast<std::shared_ptr<const solver::Scene>>(f.targets);
    bool warm = start != "blend" && previous && !previous->layers.empty();
    const auto* before = previous ? std::any_cast<std::shared_ptr<const solver::Scene>>(&previous->targets) : nullptr;
    // Whether the scene is the last solved frame's, pixel for pixel (only auto and patched ask).
    const bool unchanged = warm && start != "previous" && before && *before &&
                           (*before == scene || solver::scene_changed_fraction(**before, *scene) == 0);
    if (start == "auto") warm = unchanged;
    const std::vector<cv::Mat>* from = warm ? &previous->layers : nullptr;
    std::vector<cv::Mat> blend, patched;
    if (start == "patched") {
      const bool have_last = warm && before && *before && last_blend->scene == *before;
      if (unchanged && have_last) {
        blend = last_blend->blend;  // the same scene, the same blend
      } else if (have_last) {
        FRO_ASSIGN_OR_RETURN(blend, solver::update_linear_blend(**before, last_blend->blend, *scene, stack));
        FRO_ASSIGN_OR_RETURN(patched, solver::patched_warm_start(previous->layers, last_blend->blend, blend, kStreamPatchMarginPx));
        from = &patched;
      } else {
        FRO_ASSIGN_OR_RETURN(blend, solver::linear_blend(*scene, stack));
        if (!unchanged) from = &blend;  // no blend of the last frame: this one's own, as the blend start (computed once)
      }
      solver->set_skip_unchanged(from == &patched);
    }
    Result<solver::SolveResult> r = solver->solve(*scene, from);
    if (!r.ok()) return r.status();
    if (r->summary.termination == solver::Termination::kCancelled) return Cancelled("stream: solve abandoned at the stop");
    if (start == "patched") *last_blend = {scene, std::move(blend)};
    f.layers = std::move(r->layers);
    f.iterations = r->summary.iterations;
    f.residual = r->summary.residual_history.empty() ? 0.0 : r->summary.residual_history.back();
    f.block_update = r->summary.block_update;
    return Status::Ok();
  };
  setup.stages.on_stop = [stopping] { stopping->store(true); };
  setup.stages.align = [this](StreamFrame& f) -> Status { return output_->process_frame(f.layers, f.index, f.encoded); };
  setup.stages.present = [this](const StreamFrame& f) -> Status {
    std::lock_guard lock(rig_mutex_);
    Result<display::PresentInfo> shown = rig_->panels().present(f.encoded);
    return shown.ok() ? Status::Ok() : shown.status();
  };
  setup.description = {{"source", source},
                       {"method", c.solver.method},
                       {"model", solver::to_string(options.model)},
                       {"iterations", options.iterations},
                       {"start", c.stream.start},
                       {"targets", c.stream.targets},
                       {"retina_res", {spec.retina.width, spec.retina.height}},
                       {"gazes", spec.gazes.size()},
                       {"pupil_samples", spec.pupil_samples},
                       {"fps", fps},
                       {"queue_depth", setup.options.queue_depth}};
  return setup;
}

void RigWorkbench::stream_ended(const StreamStats& stats) {
  std::lock_guard lock(info_mutex_);
  last_stream_ = stats.to_json();
}

Result<nlohmann::json> RigWorkbench::sim_fault(const SimFaultRequest& request) {
  if (!rig_->sim()) return Unsupported("sim_fault: this rig is not simulated");
  const bool unplug = request.action == "unplug";
  if (request.device == "camera") {
    rig::UnpluggableCamera* cable = rig_->sim_camera_cable();
    if (!cable) return Unsupported("sim_fault: the camera is not the simulated one");
    cable->set_plugged(!unplug);
  } else {
    auto fw = rig_->sim_firmware();
    if (!fw || !rig_->has_stage()) return Unsupported("sim_fault: the stage is not the simulated one");
    if (unplug) fw->unplug();
    else fw->replug();
  }
  log::info("frod: sim_fault: " + request.device + " " + request.action);
  return nlohmann::json{{"device", request.device}, {"action", request.action}};
}

Result<nlohmann::json> RigWorkbench::sim_truth() {
  if (!rig_->sim()) return Unsupported("sim_truth: this rig is not simulated");
  return rig_->sim()->truth().to_json();
}

}  // namespace fro::daemon
