// fro sim-loop: closes the loop on the simulated rig (docs/SIM.md). Solves a scene with FRO for the
// rig camera's eye state, shows the layers on the simulated panels, captures at several stage
// angles, and compares each capture with the solver's predicted image for the camera at that angle
// (the camera model, rendered in the camera's own sensor sampling).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/camera.h"
#include "core/atomic_file.h"
#include "display/gamma.h"
#include "display/panel.h"
#include "sim/rig.h"
#include "solver/metrics.h"
#include "solver/render.h"
#include "solver/scene.h"
#include "solver/solve.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Result<bool> parse_on_off(const std::string& text, const std::string& option) {
  if (text == "on") return true;
  if (text == "off") return false;
  return InvalidArgument(option + ": must be on or off, got '" + text + "'");
}

// The built-in scene: one grey picture floated between the layers, with detail at every scale the
// camera resolves (a ring chirp, bars, and a smooth gradient), so focus and pupil swim both show.
solver::Scene builtin_scene(double depth_d) {
  const int W = 700, H = 350;
  cv::Mat img(H, W, CV_32FC1);
  for (int y = 0; y < H; ++y) {
    for (int x = 0; x < W; ++x) {
      const double dx = x - W * 0.3, dy = y - H * 0.5;
      const double r2 = dx * dx + dy * dy;
      double v = 0.5 + 0.4 * std::cos(r2 / 900.0);               // rings, finer outward
      if (x > W * 0.55) v = ((x / 6 + y / 40) % 2) ? 0.85 : 0.15;  // bars of 6 px
      if (y > H * 0.8) v = static_cast<double>(x) / W;             // gradient
      img.at<float>(y, x) = static_cast<float>(std::clamp(v, 0.0, 1.0));
    }
  }
  return solver::Scene::single_plane(img, depth_d);
}

// Least squares of capture = gain * predicted + offset over all pixels.
struct Normalisation {
  double gain = 1, offset = 0;
};
Normalisation fit_gain_offset(const cv::Mat& predicted, const cv::Mat& captured) {
  double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (int r = 0; r < predicted.rows; ++r) {
    const float* p = predicted.ptr<float>(r);
    const float* c = captured.ptr<float>(r);
    for (int k = 0; k < predicted.cols; ++k) {
      n += 1, sx += p[k], sy += c[k], sxx += double(p[k]) * p[k], sxy += double(p[k]) * c[k];
    }
  }
  const double det = n * sxx - sx * sx;
  Normalisation out;
  if (det > 0) {
    out.gain = (n * sxy - sx * sy) / det;
    out.offset = (sy - out.gain * sx) / n;
  }
  return out;
}

Status write_png(const std::string& path, const cv::Mat& img16) {
  std::vector<uchar> bytes;
  try {
    if (!cv::imencode(".png", img16, bytes)) return IoError(path + ": PNG encoding failed");
  } catch (const cv::Exception& e) {
    return IoError(path + ": " + e.what());
  }
  return write_file_atomic(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

cv::Mat to16(const cv::Mat& linear) {
  cv::Mat out;
  linear.convertTo(out, CV_16U, 65535.0);
  return out;
}

class SimLoopCommand final : public cli::Command {
 public:
  std::string name() const override { return "sim-loop"; }
  std::string summary() const override {
    return "Solve with FRO, show on the simulated rig, capture at several stage angles, compare with the prediction";
  }
  void declare(cli::Options& o) override {
    o.option("--imperfections", &imperfections_, "Hidden optical imperfections of the simulated rig: on or off");
    o.option("--noise", &noise_, "Camera photon and read noise: on or off");
    o.option("--seed", &seed_, "Seed of the simulated rig (its truth and its noise)");
    o.option("--scene", &scene_path_, "Scene JSON (default: a built-in grey picture at --scene-depth-d)");
    o.option("--scene-depth-d", &scene_depth_d_, "Depth of the built-in picture, diopters");
    o.option("--angles-deg", &angles_, "Stage angles to capture at, FROM:TO:STEP or a list");
    o.option("--focus-d", &focus_d_, "Camera focus, diopters (the solve's one focal depth)");
    o.option("--iters", &iterations_, "FRO iterations");
    o.option("--solve-pupil-samples", &solve_pupil_samples_, "Pupil samples per side for the solve (the prediction uses 11)");
    o.option("--sensor", &sensor_, "Camera sensor resolution WxH (same 1/2\" sensor size; default 1280x720)");
    o.option("--out", &out_dir_, "Write each capture, prediction and their difference as PNG here");
  }

  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = compute();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    const nlohmann::json& j = *out;
    std::ostringstream human;
    char line[200];
    for (const auto& a : j["per_angle"]) {
      std::snprintf(line, sizeof line, "stage %+6.2f deg  psnr %6.2f dB  (gain %.1f DN, offset %.1f DN)\n",
                    a["stage_angle_deg"].get<double>(), a["psnr_db"].get<double>(), a["gain_dn"].get<double>(),
                    a["offset_dn"].get<double>());
      human << line;
    }
    std::snprintf(line, sizeof line, "worst %.2f dB at %+.2f deg (imperfections %s, noise %s)",
                  j["worst_psnr_db"].get<double>(), j["worst_angle_deg"].get<double>(), imperfections_.c_str(),
                  noise_.c_str());
    human << line;
    return cli::emit(ctx, j, human.str());
  }

 private:
  Result<nlohmann::json> compute() {
    const auto t_start = std::chrono::steady_clock::now();
    FRO_ASSIGN_OR_RETURN(const bool imperfections, parse_on_off(imperfections_, "--imperfections"));
    FRO_ASSIGN_OR_RETURN(const bool noise, parse_on_off(noise_, "--noise"));
    FRO_ASSIGN_OR_RETURN(const std::vector<double> angles, cli::parse_range_or_list(angles_, "--angles-deg"));
    FRO_ASSIGN_OR_RETURN(const auto sensor, cli::parse_size(sensor_, "--sensor"));
    if (seed_ < 0) return InvalidArgument("--seed must be >= 0, got " + std::to_string(seed_));
    if (angles.empty() || angles.size() > 64) return InvalidArgument("--angles-deg: give 1 to 64 angles");
    for (double a : angles)
      if (std::abs(a) > 20) return OutOfRange("--angles-deg: the stage turns within +-20 deg, got " + std::to_string(a));
    if (!std::isfinite(focus_d_) || focus_d_ < 0 || focus_d_ > 10)
      return InvalidArgument("--focus-d must be in [0, 10] diopters, got " + std::to_string(focus_d_));
    if (iterations_ < 1 || iterations_ > 10000) return InvalidArgument("--iters must be 1..10000");
    if (sensor.first % 2 || sensor.second % 2 || sensor.first > 4096 || sensor.second > 4096)
      return InvalidArgument("--sensor: even sizes up to 4096, got " + sensor_);

    // The simulated rig, reached only through its backends' interfaces (and the stage).
    sim::SimOptions options;
    options.seed = static_cast<uint64_t>(seed_);
    options.imperfections = imperfections;
    options.noise = noise;
    options.sensor_width_px = sensor.first;
    options.sensor_height_px = sensor.second;
    FRO_ASSIGN_OR_RETURN(std::shared_ptr<sim::SimRig> rig, sim::SimRig::create(options));
    capture::CameraRegistry cameras;
    display::PanelRegistry panels;
    sim::add_backends(rig, cameras, panels);

    // 1. Solve with FRO for the nominal camera (what the rig config says) at the capture angles.
    solver::Scene scene;
    if (scene_path_.empty()) {
      scene = builtin_scene(scene_depth_d_);
    } else {
      FRO_ASSIGN_OR_RETURN(scene, solver::load_scene(scene_path_));
    }
    const optics::ImageSampling sensor_sampling = options.sensor_sampling();
    const optics::ViewerModel camera_model = options.nominal_camera();
    solver::ProblemSpec spec;
    spec.stack = options.layers;
    spec.eye = camera_model;
    spec.retina = {sensor_sampling.width / 2, sensor_sampling.height / 2, sensor_sampling.fov_x_deg,
                   sensor_sampling.fov_y_deg};
    spec.gazes.clear();
    for (double a : angles) spec.gazes.push_back({a, 0.0});
    spec.focal_depths_d = {focus_d_};
    spec.pupil_samples = solve_pupil_samples_;
    spec.weights = solver::WeightKind::kUniform;
    solver::SolveOptions solve_options;
    solve_options.method = solver::Method::kFro;
    solve_options.iterations = iterations_;
    const auto t_solve = std::chrono::steady_clock::now();
    FRO_ASSIGN_OR_RETURN(solver::SolveResult solved, solver::solve(scene, spec, solve_options));
    const double solve_s = seconds_since(t_solve);

    // 2. Show the layers: display-encoded (sRGB, display/gamma.h), on the panels by URI.
    const display::Encoder encoder(options.panel_transfer);
    for (size_t j = 0; j < solved.layers.size(); ++j) {
      cv::Mat bgr = solved.layers[j];
      if (bgr.channels() == 1) cv::cvtColor(bgr, bgr, cv::COLOR_GRAY2BGR);
      FRO_ASSIGN_OR_RETURN(cv::Mat encoded, encoder.encode_image(bgr));
      FRO_ASSIGN_OR_RETURN(auto panel, panels.open("sim:" + std::to_string(j)));
      FRO_RETURN_IF_ERROR(panel->show(encoded));
      FRO_RETURN_IF_ERROR(panel->commit());
    }
    // The prediction of a grey camera: the mean of the layers' channels (the mono sensor's response).
    std::vector<cv::Mat> grey_layers;
    for (const cv::Mat& l : solved.layers) {
      cv::Mat g = l;
      if (g.channels() == 3) cv::cvtColor(l, g, cv::COLOR_BGR2GRAY);  // only for colour scenes; see docs/SIM.md
      grey_layers.push_back(g);
    }

    FRO_ASSIGN_OR_RETURN(auto camera, cameras.open("sim:"));
    if (!out_dir_.empty()) FRO_RETURN_IF_ERROR(make_folder(out_dir_, "--out"));

    // 3. and 4. Capture at each angle; predict; compare.
    nlohmann::json per_angle = nlohmann::json::array();
    double worst = 1e9, worst_angle = 0, sum = 0;
    for (double angle : angles) {
      rig->set_stage_angle_deg(angle);
      // Auto-exposure: the longest of a few exposures that does not saturate.
      double exposure_us = 8000;
      capture::Frame frame;
      const auto t_capture = std::chrono::steady_clock::now();
      for (int attempt = 0;; ++attempt) {
        capture::CameraSettings s;
        s.pixel_format = capture::PixelFormat::kMono16;
        s.exposure_us = exposure_us;
        s.focus_d = focus_d_;
        FRO_RETURN_IF_ERROR(camera->configure(s));
        FRO_RETURN_IF_ERROR(camera->start());
        auto grabbed = camera->grab(std::chrono::milliseconds(10000));
        FRO_RETURN_IF_ERROR(camera->stop());
        if (!grabbed.ok()) return grabbed.status();
        frame = std::move(grabbed).value();
        double max_dn;
        cv::minMaxLoc(frame.image, nullptr, &max_dn);
        if (max_dn < 4095 || attempt == 5) break;
        exposure_us *= 0.6;
      }
      const double capture_ms = 1000 * seconds_since(t_capture);
      const auto t_predict = std::chrono::steady_clock::now();
      FRO_ASSIGN_OR_RETURN(cv::Mat predicted,
                           solver::render_retina(grey_layers, spec.stack, camera_model, optics::Gaze{angle, 0.0}, focus_d_,
                                                 sensor_sampling, 11));
      const double predict_ms = 1000 * seconds_since(t_predict);
      cv::Mat captured;
      frame.image.convertTo(captured, CV_32F);
      const Normalisation norm = fit_gain_offset(predicted, captured);
      cv::Mat normalised = (captured - norm.offset) / (norm.gain != 0 ? norm.gain : 1.0);
      const double mse = cv::norm(normalised, predicted, cv::NORM_L2SQR) / static_cast<double>(predicted.total());
      const double psnr = solver::psnr_from_mse(mse);
      if (psnr < worst) worst = psnr, worst_angle = angle;
      sum += psnr;
      per_angle.push_back({{"stage_angle_deg", angle},
                           {"psnr_db", psnr},
                           {"gain_dn", norm.gain},
                           {"offset_dn", norm.offset},
                           {"exposure_us", exposure_us},
                           {"frame_id", frame.frame_id},
                           {"capture_ms", capture_ms},
                           {"predict_ms", predict_ms}});
      if (!out_dir_.empty()) {
        char tag[32];
        std::snprintf(tag, sizeof tag, "%+.2f", angle);
        const std::string base = out_dir_ + "/angle_" + tag;
        FRO_RETURN_IF_ERROR(write_png(base + "_capture.png", to16(cv::min(cv::max(normalised, 0.0), 1.0))));
        FRO_RETURN_IF_ERROR(write_png(base + "_predicted.png", to16(cv::min(cv::max(predicted, 0.0), 1.0))));
        cv::Mat diff = cv::abs(normalised - predicted) * 10.0;  // x10 to be visible
        FRO_RETURN_IF_ERROR(write_png(base + "_diff_x10.png", to16(cv::min(diff, 1.0))));
      }
    }

    nlohmann::json j = {
        {"class", "SIM_LOOP"},
        {"seed", seed_},
        {"imperfections", imperfections},
        {"noise", noise},
        {"scene", scene_path_.empty() ? "builtin" : scene_path_},
        {"layers_d", {options.layers.layers[0].depth_d, options.layers.layers[1].depth_d}},
        {"focus_d", focus_d_},
        {"sensor", {sensor_sampling.width, sensor_sampling.height}},
        {"sensor_fov_deg", {sensor_sampling.fov_x_deg, sensor_sampling.fov_y_deg}},
        {"camera_model", {{"pupil_radius_mm", camera_model.pupil_radius_m * 1000}, {"axis_mm", camera_model.axis_distance_m * 1000}}},
        {"solve",
         {{"method", "fro"},
          {"iterations", solved.summary.iterations},
          {"pupil_samples", solve_pupil_samples_},
          {"retina", {spec.retina.width, spec.retina.height}},
          {"residual_final", solved.summary.residual_history.empty() ? 0.0 : solved.summary.residual_history.back()},
          {"time_s", solve_s}}},
        {"prediction", "solver::render_retina of the solved linear layers for the nominal camera (12 mm f/2.8, axis 35 mm) "
                       "at the commanded stage angle and the focus, in the sensor's sampling, 11 x 11 pupil samples"},
        {"normalisation", "per capture, least squares capture_dn = gain * predicted + offset (absorbs exposure, camera gain, "
                          "the panels' luminance and black level); psnr_db = 10 log10(1 / mse) of (capture - offset) / gain "
                          "against the prediction, whole sensor"},
        {"per_angle", per_angle},
        {"worst_psnr_db", worst},
        {"worst_angle_deg", worst_angle},
        {"mean_psnr_db", sum / angles.size()},
        {"truth", rig->truth().to_json()},  // for the report only; nothing above read it
        {"time_s", seconds_since(t_start)},
    };
    if (!out_dir_.empty()) j["out"] = out_dir_;
    return j;
  }

  std::string imperfections_ = "off", noise_ = "off", angles_ = "-4:4:2", sensor_ = "1280x720", scene_path_, out_dir_;
  int seed_ = 1, iterations_ = 20, solve_pupil_samples_ = 5;
  double focus_d_ = 0.7, scene_depth_d_ = 0.7;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", SimLoopCommand);
}  // namespace fro
