// fro calibrate axis|color: the rig's two calibrations (calib/), on the simulated rig or a rig
// config. On a simulated rig the reply also holds the hidden truth and the errors against it.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <sstream>
#include <unistd.h>

#include "calib/axis_calibration.h"
#include "calib/color_calibration.h"
#include "calib/interactive.h"
#include "core/calibration_file.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"
#include "rig/config.h"
#include "rig/rig.h"
#include "tools/fro/calibrate_sim_rig.h"

namespace fro {
namespace {

using nlohmann::json;

json pair_json(const std::array<double, 2>& p) { return json::array({p[0], p[1]}); }

// Errors of a colour calibration against the sim's truth.
struct ColorTruthErrors {
  double scale_err_max = 0, offset_err_max_px = 0, fringe_rms_px = 0, fringe_rms_uncorrected_px = 0;
};
ColorTruthErrors color_errors(const ColorCalibration& cal, const sim::SimTruth& truth, const optics::LayerStack& layers) {
  ColorTruthErrors e;
  double sum = 0, sum0 = 0;
  long n = 0;
  for (size_t j = 0; j < cal.layers.size() && j < truth.layers.size(); ++j) {
    const auto& s = layers.layers[j].sampling;
    const double kx = (s.width - 1) / 2.0, ky = (s.height - 1) / 2.0;
    for (size_t c = 0; c < 3; ++c) {
      if (static_cast<int>(c) == cal.reference_channel) continue;
      const sim::ChannelImaging& t = truth.layers[j].channel[c];
      const ChannelAlignment& a = cal.layers[j].channels[c];
      const double m[2] = {t.magnification_x, t.magnification_y}, sh[2] = {t.offset_x_px, t.offset_y_px};
      for (int k = 0; k < 2; ++k) {
        e.scale_err_max = std::max(e.scale_err_max, std::abs(a.scale[static_cast<size_t>(k)] - 1.0 / m[k]));
        e.offset_err_max_px = std::max(e.offset_err_max_px, std::abs(a.offset_px[static_cast<size_t>(k)] + sh[k] / m[k]));
      }
      // The fringe over the whole panel: where the corrected channel lands against where it should.
      for (int y = 0; y < s.height; y += 5) {
        for (int x = 0; x < s.width; x += 5) {
          const double sx = kx + a.scale[0] * (x - kx) + a.offset_px[0], sy = ky + a.scale[1] * (y - ky) + a.offset_px[1];
          const double dx = kx + m[0] * (sx - kx) + sh[0] - x, dy = ky + m[1] * (sy - ky) + sh[1] - y;
          const double ux = kx + m[0] * (x - kx) + sh[0] - x, uy = ky + m[1] * (y - ky) + sh[1] - y;
          sum += dx * dx + dy * dy;
          sum0 += ux * ux + uy * uy;
          ++n;
        }
      }
    }
  }
  e.fringe_rms_px = n ? std::sqrt(sum / n) : 0;
  e.fringe_rms_uncorrected_px = n ? std::sqrt(sum0 / n) : 0;
  return e;
}

json fit_json(const AxisFit& f) {
  return {{"axis_mm", f.axis_distance_mm.value},
          {"axis_std_mm", f.axis_distance_mm.std_dev},
          {"stage_offset_deg", f.stage_offset_deg.value},
          {"stage_offset_std_deg", f.stage_offset_deg.std_dev},
          {"layer_offset_px", f.layer_offset_px.value},
          {"layer_offset_std_px", f.layer_offset_px.std_dev},
          {"residual_rms_px", f.residual_rms_px},
          {"max_abs_residual_px", f.max_abs_residual_px},
          {"iterations", f.iterations},
          {"converged", f.converged}};
}

class CalibrateCommand final : public cli::Command {
 public:
  std::string name() const override { return "calibrate"; }
  std::string summary() const override {
    return "Calibrate the rig: 'axis' (rotation axis, three-step cross marks) or 'color' (per-colour alignment)";
  }
  void declare(cli::Options& o) override {
    o.positional("what", &what_, "axis | color", true);
    o.option("--rig", &rig_, "The rig: a rig CONFIG file (JSON, docs/DAEMON.md), or sim[:seed=N,eye,noise=off,...]");
    o.flag("--eye", &eye_, "The eye variant: rotation axis 12.5 mm behind the pupil instead of 35 mm");
    o.flag("--interactive", &interactive_, "axis: move the front cross with the arrow keys (Enter accepts, Esc aborts)");
    o.option("--angles", &angles_, "axis: stage angles, deg (list or from:to:step)");
    o.option("--frames", &frames_, "Camera frames averaged per capture");
    o.option("--dots", &dots_, "color: dot grid, COLSxROWS");
    o.option("--out", &out_, "Write (or update) this calibration file, atomically");
    o.option("--seeds", &seeds_, "sim only: repeat over seeds 1..N and report the mean and worst errors");
  }

  int run(const cli::Context& ctx) override {
    if (what_ != "axis" && what_ != "color")
      return cli::fail(ctx, name(), InvalidArgument("what: must be 'axis' or 'color', got '" + what_ + "'"));
    if (seeds_ > 0) {
      Result<json> sweep = run_sweep(ctx);
      if (!sweep.ok()) return cli::fail(ctx, name(), sweep.status());
      return cli::emit(ctx, *sweep, sweep_human(*sweep));
    }
    Result<json> out = run_once(ctx, std::nullopt);
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    return cli::emit(ctx, *out, human(*out));
  }

 private:
  // The rig a calibration runs on: a simulated rig built from a sim spec, or the backends a rig
  // config names (which may themselves be simulated). Truth exists only for simulated rigs.
  struct Target {
    std::unique_ptr<calib::SimRigBinding> sim_binding;
    std::unique_ptr<rig::Rig> config_rig;
    calib::RigIo io;
    const sim::SimTruth* truth = nullptr;
  };

  bool rig_is_sim_spec() const { return rig_ == "sim" || rig_.rfind("sim:", 0) == 0; }

  Result<sim::SimOptions> sim_options(std::optional<uint64_t> seed) const {
    FRO_ASSIGN_OR_RETURN(sim::SimOptions o, sim::parse_sim_spec(rig_));
    if (eye_) o.eye = true;
    if (seed) o.seed = *seed;
    return o;
  }

  Result<json> run_once(const cli::Context& ctx, std::optional<uint64_t> seed) {
    (void)ctx;
    Target t;
    if (rig_is_sim_spec()) {
      FRO_ASSIGN_OR_RETURN(sim::SimOptions so, sim_options(seed));
      const std::string rig_id = seed ? "sim:seed=" + std::to_string(*seed) : rig_;
      FRO_ASSIGN_OR_RETURN(t.sim_binding, calib::bind_sim_rig(so, rig_id));
      t.io = t.sim_binding->io;
      t.truth = &t.sim_binding->rig->truth();
    } else {
      if (eye_) return InvalidArgument("--eye: only for a simulated rig (--rig sim...); a rig config names its own camera");
      FRO_ASSIGN_OR_RETURN(rig::RigConfig config, rig::load_rig_config(rig_));
      FRO_ASSIGN_OR_RETURN(t.config_rig, rig::Rig::open(config));
      if (!t.config_rig->has_stage() && what_ == "axis")
        return FailedPrecondition("--rig " + rig_ + ": the axis calibration turns the camera, and the config names no stage");
      t.io = t.config_rig->rig_io();
      if (t.config_rig->sim()) t.truth = &t.config_rig->sim()->truth();
    }
    return what_ == "axis" ? axis(t) : color(t);
  }

  Result<json> axis(Target& b) {
    calib::AxisCalibrationOptions o;
    if (!angles_.empty()) {
      FRO_ASSIGN_OR_RETURN(o.stage_angles_deg, cli::parse_range_or_list(angles_, "--angles"));
    }
    if (frames_ > 0) o.frames_averaged = frames_;
    std::unique_ptr<calib::FrontCrossAligner> aligner;
    std::unique_ptr<calib::Terminal> terminal;
    if (interactive_) {
      FRO_ASSIGN_OR_RETURN(terminal, calib::Terminal::open());
      aligner = std::make_unique<calib::InteractiveAligner>(*terminal);
    } else {
      aligner = std::make_unique<calib::AutomaticAligner>();
    }
    FRO_ASSIGN_OR_RETURN(calib::AxisCalibrationReport rep, calib::calibrate_axis(b.io, o, *aligner));
    terminal.reset();  // the terminal back to normal before anything is printed
    const AxisCalibration& cal = rep.calibration;
    json measurements = json::array();
    for (size_t i = 0; i < cal.measurements.size(); ++i) {
      const AxisMeasurement& m = cal.measurements[i];
      measurements.push_back({{"stage_angle_deg", m.stage_angle_deg},
                              {"back_cross_px", pair_json(m.back_cross_px)},
                              {"front_cross_px", pair_json(m.front_cross_px)},
                              {"back_seen_camera_px", pair_json(m.back_seen_camera_px)},
                              {"overlap_error_camera_px", m.overlap_error_camera_px},
                              {"loop_steps", m.loop_steps},
                              {"residual_px", rep.fit.residuals_traced_px[i]},
                              {"residual_eq1_px", rep.fit.residuals_eq1_px[i]}});
    }
    json j = {{"class", "CALIBRATE_AXIS"},
              {"rig", b.io.rig_id},
              {"method", cal.method},
              {"axis_mm", cal.traced.axis_distance_mm.value},
              {"axis_std_mm", cal.traced.axis_distance_mm.std_dev},
              {"stage_offset_deg", cal.traced.stage_offset_deg.value},
              {"stage_offset_std_deg", cal.traced.stage_offset_deg.std_dev},
              {"residual_rms_px", cal.traced.residual_rms_px},
              {"traced", fit_json(cal.traced)},
              {"eq1", fit_json(cal.eq1)},
              {"noise_px", rep.fit.noise_px},
              {"front_layer", cal.front_layer},
              {"back_layer", cal.back_layer},
              {"layer_depths_d", {cal.front_depth_d, cal.back_depth_d}},
              {"layer_depths_std_d", {rep.front_depth_std_d, rep.back_depth_std_d}},
              {"depths_from", cal.depths_from},
              {"frames_averaged", cal.frames_averaged},
              {"measurements", measurements},
              {"frames", rep.frames},
              {"loop_steps", rep.loop_steps},
              {"exposure_us", rep.exposure_us},
              {"seconds", rep.seconds}};
    {
      // r goes with 1 / (d1 - d2): the depths' uncertainty adds to the fit's.
      const double gap = cal.front_depth_d - cal.back_depth_d;
      const double rel = std::hypot(rep.front_depth_std_d, rep.back_depth_std_d) / std::abs(gap);
      j["axis_std_with_depths_mm"] = std::hypot(cal.traced.axis_distance_mm.std_dev, cal.traced.axis_distance_mm.value * rel);
    }
    if (!out_.empty()) FRO_RETURN_IF_ERROR(write_section(b.io.rig_id, cal, std::nullopt));
    if (!out_.empty()) j["file"] = out_;
    if (!b.truth) return j;
    const sim::SimTruth& t = *b.truth;
    const double r_true = t.camera.axis_distance_m * 1000.0;
    j["axis_mm_true"] = r_true;
    j["axis_err_mm"] = cal.traced.axis_distance_mm.value - r_true;
    j["axis_eq1_err_mm"] = cal.eq1.axis_distance_mm.value - r_true;
    j["stage_offset_true_deg"] = t.camera.stage_angle_offset_deg;
    j["stage_offset_err_deg"] = cal.traced.stage_offset_deg.value - t.camera.stage_angle_offset_deg;
    j["layer_depths_true_d"] = {t.true_depth_d(static_cast<size_t>(cal.front_layer), b.io.layers),
                                t.true_depth_d(static_cast<size_t>(cal.back_layer), b.io.layers)};
    return j;
  }

  Result<json> color(Target& b) {
    calib::ColorCalibrationOptions o;
    if (frames_ > 0) o.frames_averaged = frames_;
    if (!dots_.empty()) {
      FRO_ASSIGN_OR_RETURN(auto d, cli::parse_size(dots_, "--dots"));
      o.dots = {d.first, d.second};
    }
    FRO_ASSIGN_OR_RETURN(calib::ColorCalibrationReport rep, calib::calibrate_color(b.io, o));
    const ColorCalibration& cal = rep.calibration;
    json layers = json::array();
    for (const LayerAlignment& l : cal.layers) {
      json lj;
      for (size_t c = 0; c < 3; ++c) {
        const ChannelAlignment& a = l.channels[c];
        lj[kChannelNames[c]] = {{"magnification", pair_json(a.magnification)},
                                {"magnification_std", pair_json(a.magnification_std)},
                                {"shift_px", pair_json(a.shift_px)},
                                {"shift_std_px", pair_json(a.shift_std_px)},
                                {"scale", pair_json(a.scale)},
                                {"offset_px", pair_json(a.offset_px)}};
      }
      layers.push_back(lj);
    }
    json j = {{"class", "CALIBRATE_COLOR"},
              {"rig", b.io.rig_id},
              {"method", cal.method},
              {"reference_channel", kChannelNames[static_cast<size_t>(cal.reference_channel)]},
              {"dots", {cal.dots_x, cal.dots_y}},
              {"dots_detected", cal.dots_detected},
              {"dots_rejected", cal.dots_rejected},
              {"dots_missing", rep.dots_missing},
              {"dots_spurious", rep.dots_spurious},
              {"residual_rms_before_px", cal.residual_rms_before_px},
              {"residual_rms_after_px", cal.residual_rms_after_px},
              {"fringe_rms_measured_px", rep.fringe_rms_measured_px},
              {"camera_px_per_panel_px", rep.fit.camera_px_per_panel_px},
              {"layers", layers},
              {"frames", rep.frames},
              {"seconds", rep.seconds}};
    if (!out_.empty()) FRO_RETURN_IF_ERROR(write_section(b.io.rig_id, std::nullopt, cal));
    if (!out_.empty()) j["file"] = out_;
    if (!b.truth) return j;
    const ColorTruthErrors e = color_errors(cal, *b.truth, b.io.layers);
    j["scale_err_max"] = e.scale_err_max;
    j["offset_err_max_px"] = e.offset_err_max_px;
    j["fringe_rms_px"] = e.fringe_rms_px;
    j["fringe_rms_uncorrected_px"] = e.fringe_rms_uncorrected_px;
    j["truth"] = b.truth->to_json();
    return j;
  }

  // Updates one section of the calibration file, keeping the other. A file that exists but cannot be
  // read (newer schema, hand-edited) is left alone and the command fails.
  Status write_section(const std::string& rig_id, std::optional<AxisCalibration> axis, std::optional<ColorCalibration> color) {
    CalibrationFile file;
    Result<CalibrationFile> old = read_calibration_file(out_);
    if (old.ok()) {
      file = *old;
    } else if (old.status().code() != ErrorCode::kNotFound) {
      return old.status().with_context("--out: the existing calibration file is left as it is");
    }
    file.rig_id = rig_id;
    if (axis) file.axis = axis;
    if (color) file.color = color;
    return write_calibration_file(out_, file);
  }

  Result<json> run_sweep(const cli::Context& ctx) {
    if (rig_.rfind("sim", 0) != 0) return InvalidArgument("--seeds: only for a simulated rig (--rig sim...)");
    if (interactive_) return InvalidArgument("--seeds: not with --interactive");
    json runs = json::array();
    std::vector<std::string> keys = what_ == "axis" ? std::vector<std::string>{"axis_err_mm", "axis_eq1_err_mm", "stage_offset_err_deg", "seconds"}
                                                    : std::vector<std::string>{"scale_err_max", "offset_err_max_px", "fringe_rms_px",
                                                                               "fringe_rms_measured_px", "seconds"};
    std::map<std::string, std::pair<double, double>> stats;  // sum of |v|, worst |v|
    for (int s = 1; s <= seeds_; ++s) {
      FRO_ASSIGN_OR_RETURN(json r, run_once(ctx, static_cast<uint64_t>(s)));
      json row = {{"seed", s}};
      for (const std::string& k : keys) {
        const double v = r[k].get<double>();
        row[k] = v;
        stats[k].first += std::abs(v);
        stats[k].second = std::max(stats[k].second, std::abs(v));
      }
      if (what_ == "axis") {
        for (const char* k : {"axis_mm", "axis_std_mm", "axis_std_with_depths_mm", "axis_mm_true", "layer_depths_d", "layer_depths_true_d"}) row[k] = r[k];
      }
      runs.push_back(row);
    }
    json summary;
    for (const std::string& k : keys) summary[k] = {{"mean_abs", stats[k].first / seeds_}, {"worst_abs", stats[k].second}};
    return json{{"class", what_ == "axis" ? "CALIBRATE_AXIS_SWEEP" : "CALIBRATE_COLOR_SWEEP"},
                {"rig", rig_},
                {"eye", eye_},
                {"seeds", seeds_},
                {"summary", summary},
                {"runs", runs}};
  }

  std::string human(const json& j) const {
    std::ostringstream os;
    char line[256];
    if (j["class"] == "CALIBRATE_AXIS") {
      std::snprintf(line, sizeof line, "axis distance   %.3f +- %.3f mm (traced)   %.3f +- %.3f mm (Eq. 1)\n",
                    j["axis_mm"].get<double>(), j["axis_std_mm"].get<double>(), j["eq1"]["axis_mm"].get<double>(),
                    j["eq1"]["axis_std_mm"].get<double>());
      os << line;
      std::snprintf(line, sizeof line, "stage offset    %.4f +- %.4f deg   residual rms %.4f px\n", j["stage_offset_deg"].get<double>(),
                    j["stage_offset_std_deg"].get<double>(), j["residual_rms_px"].get<double>());
      os << line;
      if (j.contains("axis_mm_true")) {  // simulated rigs only
        std::snprintf(line, sizeof line, "truth           %.3f mm (error %+.3f mm), offset %.4f deg\n", j["axis_mm_true"].get<double>(),
                      j["axis_err_mm"].get<double>(), j["stage_offset_true_deg"].get<double>());
        os << line;
      }
      std::snprintf(line, sizeof line, "%zu angles, %d frames, %.2f s", j["measurements"].size(), j["frames"].get<int>(),
                    j["seconds"].get<double>());
      os << line;
    } else {
      for (size_t l = 0; l < j["layers"].size(); ++l) {
        for (const char* c : kChannelNames) {
          const json& a = j["layers"][l][c];
          std::snprintf(line, sizeof line, "layer %zu %s  scale %.6f %.6f  offset %+.3f %+.3f px\n", l, c, a["scale"][0].get<double>(),
                        a["scale"][1].get<double>(), a["offset_px"][0].get<double>(), a["offset_px"][1].get<double>());
          os << line;
        }
      }
      std::snprintf(line, sizeof line, "residual rms %.3f px before, %.3f px after; fringe measured after correction %.3f px\n",
                    j["residual_rms_before_px"].get<double>(), j["residual_rms_after_px"].get<double>(),
                    j["fringe_rms_measured_px"].get<double>());
      os << line;
      if (j.contains("scale_err_max")) {  // simulated rigs only
        std::snprintf(line, sizeof line, "against truth: scale %.2e, offset %.3f px, fringe %.3f px\n", j["scale_err_max"].get<double>(),
                      j["offset_err_max_px"].get<double>(), j["fringe_rms_px"].get<double>());
        os << line;
      }
      std::snprintf(line, sizeof line, "%d frames, %.2f s", j["frames"].get<int>(), j["seconds"].get<double>());
      os << line;
    }
    return os.str();
  }

  std::string sweep_human(const json& j) const {
    std::ostringstream os;
    for (auto it = j["summary"].begin(); it != j["summary"].end(); ++it) {
      char line[160];
      std::snprintf(line, sizeof line, "%-24s mean |.| %.5f   worst %.5f\n", it.key().c_str(), it.value()["mean_abs"].get<double>(),
                    it.value()["worst_abs"].get<double>());
      os << line;
    }
    return os.str();
  }

  std::string what_, rig_ = "sim", angles_, dots_, out_;
  bool eye_ = false, interactive_ = false;
  int frames_ = 0, seeds_ = 0;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", CalibrateCommand);
}  // namespace fro
