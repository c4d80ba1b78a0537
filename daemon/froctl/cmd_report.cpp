// froctl report --dir OUT: the bench session's report.html, from the JSON results and images that
// scripts/session.sh collected in OUT (each step's froctl --json output, the layer images, the
// photographs). Steps that did not run are listed with their reason; no figure is ever made up.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "core/atomic_file.h"
#include "core/json_fields.h"
#include "daemon/froctl/froctl.h"
#include "tools/cli/command.h"
#include "tools/plot/plot.h"

namespace fro::froctl {
namespace {

namespace fs = std::filesystem;

std::string esc(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

std::string num(double v, int precision = 3) {
  if (!std::isfinite(v)) return "n/a";
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(precision);
  os << v;
  return os.str();
}

double get(const nlohmann::json& j, const std::string& pointer, double fallback = NAN) {
  try {
    const auto& v = j.at(nlohmann::json::json_pointer(pointer));
    return v.is_number() ? v.get<double>() : fallback;
  } catch (const std::exception&) {
    return fallback;
  }
}

class Report {
 public:
  explicit Report(std::string dir) : dir_(std::move(dir)) {}

  // A step's JSON output; nullopt (with the reason noted) when the step failed or did not run.
  std::optional<nlohmann::json> step(const std::string& name, const std::string& title) {
    const fs::path json = fs::path(dir_) / (name + ".json");
    const fs::path err = fs::path(dir_) / (name + ".err");
    Result<std::string> text = read_file(json.string(), 64u << 20);
    if (text.ok() && !text->empty()) {
      Result<nlohmann::json> j = parse_json(*text, json.string());
      if (j.ok() && j->is_object()) {
        steps_.push_back({title, "done", ""});
        return *j;
      }
    }
    std::string why = "not run";
    if (Result<std::string> e = read_file(err.string(), 1u << 20); e.ok() && !e->empty()) why = *e;
    steps_.push_back({title, "skipped", why});
    return std::nullopt;
  }

  // Draws a chart to DIR/plots/NAME.png and returns the <img> tag ("" when it could not be drawn).
  std::string chart(const std::string& name, const plot::Chart& c) {
    if (c.series.empty()) return "";
    fs::create_directories(fs::path(dir_) / "plots");
    const std::string rel = "plots/" + name + ".png";
    Result<cv::Mat> img = plot::render_chart(c);
    if (!img.ok() || !plot::write_png((fs::path(dir_) / rel).string(), *img).ok()) return "<p>(chart " + esc(name) + " failed)</p>";
    return "<img src=\"" + rel + "\" alt=\"" + esc(c.title) + "\">";
  }

  std::string img(const std::string& rel, const std::string& alt, int width = 0) const {
    if (!fs::exists(fs::path(dir_) / rel)) return "<span class=missing>(" + esc(rel) + " missing)</span>";
    return "<img src=\"" + esc(rel) + "\" alt=\"" + esc(alt) + "\"" + (width ? " width=" + std::to_string(width) : "") + ">";
  }

  std::ostringstream body;
  struct Step {
    std::string title, state, why;
  };
  std::vector<Step> steps_;
  const std::string dir_;
};

class ReportCommand final : public cli::Command {
 public:
  std::string name() const override { return "report"; }
  std::string summary() const override { return "Write report.html for a bench session's output folder"; }
  void declare(cli::Options& o) override { o.option("--dir", &dir_, "The session's output folder"); }
  int run(const cli::Context& ctx) override {
    if (dir_.empty()) return cli::fail(ctx, name(), InvalidArgument("--dir is required"));
    Result<nlohmann::json> r = write();
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    return cli::emit(ctx, *r, "report written to " + (*r)["report"].get<std::string>());
  }

 private:
  Result<nlohmann::json> write() {
    Report R(dir_);
    auto& b = R.body;
    const std::vector<std::string> methods = {"fro", "ro", "lfs", "blend"};

    // ---- calibrations
    b << "<h2>1. Rotation-axis calibration (three-step cross marks)</h2>\n";
    if (auto axis = R.step("calibrate_axis", "axis calibration")) {
      const auto& a = *axis;
      b << "<table><tr><th>model</th><th>axis r (mm)</th><th>std (mm)</th><th>stage offset (deg)</th><th>residual rms (px)</th></tr>\n";
      for (const char* m : {"traced", "eq1"})
        b << "<tr><td>" << m << "</td><td>" << num(get(a, std::string("/") + m + "/axis_mm/value")) << "</td><td>"
          << num(get(a, std::string("/") + m + "/axis_mm/std")) << "</td><td>" << num(get(a, std::string("/") + m + "/stage_offset_deg/value"))
          << "</td><td>" << num(get(a, std::string("/") + m + "/residual_rms_px"), 4) << "</td></tr>\n";
      b << "</table>\n";
      if (auto truth = R.step("sim_truth", "simulator truth (for comparison)")) {
        const double t = get(*truth, "/camera/axis_mm");
        b << "<p>Simulator truth: r = " << num(t) << " mm; error of the traced fit "
          << num(get(a, "/traced/axis_mm/value") - t) << " mm.</p>\n";
      }
      b << "<p>" << num(get(a, "/seconds"), 1) << " s, " << a.value("frames", 0) << " frames, " << a.value("loop_steps", 0)
        << " closed-loop steps.</p>\n";
      plot::Chart c;
      c.title = "Axis fit residuals per stage angle";
      c.x_label = "stage angle (deg)";
      c.y_label = "residual (front-layer px)";
      std::vector<double> angles;
      for (const auto& m : a.value("measurements", nlohmann::json::array())) angles.push_back(m.value("stage_angle_deg", 0.0));
      for (const char* k : {"residuals_traced_px", "residuals_eq1_px"}) {
        plot::Series s;
        s.label = std::string(k) == "residuals_traced_px" ? "traced geometry" : "Eq. 1";
        s.x = angles;
        for (const auto& v : a.value(k, nlohmann::json::array())) s.y.push_back(v.get<double>());
        s.markers = true;
        if (s.y.size() == s.x.size() && !s.x.empty()) c.series.push_back(s);
      }
      b << R.chart("axis_residuals", c) << "\n";
    } else {
      b << "<p class=skipped>Skipped: " << esc(R.steps_.back().why) << "</p>\n";
    }

    b << "<h2>2. Colour calibration (dot grids, per layer and channel)</h2>\n";
    if (auto color = R.step("calibrate_color", "colour calibration")) {
      const auto& c = *color;
      b << "<p>Channel-to-reference residual rms: " << num(get(c, "/residual_rms_before_px"), 4) << " px before, "
        << num(get(c, "/residual_rms_after_px"), 4) << " px after the fit; measured fringes with the correction applied "
        << num(get(c, "/fringe_rms_measured_px"), 4) << " px. " << c.value("observations", 0) << " dot observations, "
        << c.value("outliers", 0) << " outliers; " << num(get(c, "/seconds"), 1) << " s.</p>\n";
      b << "<table><tr><th>layer</th><th>channel</th><th>magnification x</th><th>y</th><th>shift x (px)</th><th>y</th></tr>\n";
      plot::Chart ch;
      ch.title = "Fitted chromatic shift per layer and channel";
      ch.x_label = "channel (0 r, 1 g, 2 b)";
      ch.y_label = "shift x (panel px)";
      int li = 0;
      for (const auto& layer : c.value("layers", nlohmann::json::array())) {
        plot::Series s;
        s.label = "layer " + std::to_string(li);
        s.markers = true;
        int ci = 0;
        for (const char* name : {"r", "g", "b"}) {
          const auto& a = layer.value(name, nlohmann::json::object());
          b << "<tr><td>" << li << "</td><td>" << name << "</td><td>" << num(get(a, "/magnification/0"), 5) << "</td><td>"
            << num(get(a, "/magnification/1"), 5) << "</td><td>" << num(get(a, "/shift_px/0"), 3) << "</td><td>"
            << num(get(a, "/shift_px/1"), 3) << "</td></tr>\n";
          s.x.push_back(ci++);
          s.y.push_back(get(a, "/shift_px/0"));
        }
        ch.series.push_back(s);
        ++li;
      }
      b << "</table>\n" << R.chart("color_shifts", ch) << "\n";
      plot::Chart rr;
      rr.title = "Colour residual rms before and after the fit";
      rr.x_label = "0 before, 1 after";
      rr.y_label = "rms (panel px)";
      plot::Series s;
      s.label = "residual rms";
      s.x = {0, 1};
      s.y = {get(c, "/residual_rms_before_px"), get(c, "/residual_rms_after_px")};
      s.markers = true;
      rr.series.push_back(s);
      b << R.chart("color_residuals", rr) << "\n";
    } else {
      b << "<p class=skipped>Skipped: " << esc(R.steps_.back().why) << "</p>\n";
    }

    // ---- solves
    b << "<h2>3. The scene solved with FRO, RO, LFS and blending</h2>\n";
    std::map<std::string, nlohmann::json> solves;
    for (const auto& m : methods)
      if (auto s = R.step("solve_" + m, "solve " + m)) solves[m] = *s;
      else b << "<p class=skipped>" << m << " skipped: " << esc(R.steps_.back().why) << "</p>\n";
    if (!solves.empty()) {
      // How the figures were measured: the solves use the rig's pupil sampling, the metrics and
      // contrast curves their own (the session chooses it for time; docs/BENCHMARKS.md).
      const nlohmann::json& first = solves.count("fro") ? solves["fro"] : solves.begin()->second;
      b << "<p>Metrics and contrast curves rendered with " << first.value("metrics", nlohmann::json::object()).value("pupil_samples", 0)
        << " x " << first.value("metrics", nlohmann::json::object()).value("pupil_samples", 0)
        << " pupil samples, over the solve's " << first.value("views", 0) << " views (gazes x focal depths).</p>\n";
      b << "<table><tr><th>method</th><th>model</th><th>iterations</th><th>setup (s)</th><th>solve (s)</th><th>total (s)</th>"
           "<th>residual</th><th>worst-gaze F_PSNR (dB)</th><th>mean F_PSNR (dB)</th></tr>\n";
      for (const auto& [m, s] : solves)
        b << "<tr><td>" << m << "</td><td>" << esc(s.value("model", "")) << "</td><td>" << s.value("iterations", 0) << "</td><td>"
          << num(get(s, "/setup_s"), 2) << "</td><td>" << num(get(s, "/solve_s"), 2) << "</td><td>" << num(get(s, "/time_s"), 2)
          << "</td><td>" << num(get(s, "/residual"), 5) << "</td><td>" << num(get(s, "/metrics/worst_gaze_fpsnr_db"), 2) << "</td><td>"
          << num(get(s, "/metrics/mean_fpsnr_db"), 2) << "</td></tr>\n";
      b << "</table>\n<h3>Layer images</h3>\n<table><tr><th>method</th><th>layer 0</th><th>layer 1</th></tr>\n";
      for (const auto& [m, s] : solves)
        b << "<tr><td>" << m << "</td><td>" << R.img("layers/" + m + "/layer_0.png", m + " layer 0", 350) << "</td><td>"
          << R.img("layers/" + m + "/layer_1.png", m + " layer 1", 350) << "</td></tr>\n";
      b << "</table>\n";
      plot::Chart fp;
      fp.title = "F_PSNR per gaze (exact model, averaged over the focal set)";
      fp.x_label = "gaze (deg)";
      fp.y_label = "F_PSNR (dB)";
      plot::Chart res;
      res.title = "Solver residual per iteration";
      res.x_label = "iteration";
      res.y_label = "weighted rms residual";
      for (const auto& [m, s] : solves) {
        plot::Series g;
        g.label = m;
        g.markers = true;
        for (const auto& pg : s.value("metrics", nlohmann::json::object()).value("per_gaze", nlohmann::json::array())) {
          g.x.push_back(pg.value("gaze_deg", 0.0));
          g.y.push_back(pg.value("fpsnr_db", 0.0));
        }
        if (!g.x.empty()) fp.series.push_back(g);
        plot::Series h;
        h.label = m;
        int i = 0;
        for (const auto& v : s.value("residual_history", nlohmann::json::array())) {
          h.x.push_back(i++);
          h.y.push_back(v.get<double>());
        }
        if (h.x.size() > 1) res.series.push_back(h);
      }
      b << R.chart("fpsnr_per_gaze", fp) << "\n" << R.chart("residual_history", res) << "\n";
      // Contrast curves, one chart per gaze.
      std::set<double> gazes;
      for (const auto& [m, s] : solves)
        for (const auto& c : s.value("contrast", nlohmann::json::array())) gazes.insert(c.value("gaze_deg", 0.0));
      b << "<h3>Contrast-ratio curves against accommodation (simulated eye)</h3>\n";
      for (double g : gazes) {
        plot::Chart cc;
        cc.title = "Contrast ratio vs focus, gaze " + num(g, 0) + " deg";
        cc.x_label = "eye focus (D)";
        cc.y_label = "contrast ratio";
        for (const auto& [m, s] : solves)
          for (const auto& c : s.value("contrast", nlohmann::json::array())) {
            if (c.value("gaze_deg", 0.0) != g) continue;
            plot::Series sr;
            sr.label = m + " (peak " + num(c.value("peak_d", 0.0), 2) + " D)";
            for (const auto& v : c.value("focus_d", nlohmann::json::array())) sr.x.push_back(v.get<double>());
            for (const auto& v : c.value("ratio", nlohmann::json::array())) sr.y.push_back(v.get<double>());
            if (!c.empty()) cc.vertical_markers = {c.value("target_depth_d", 0.0)};
            if (sr.x.size() == sr.y.size() && !sr.x.empty()) cc.series.push_back(sr);
          }
        b << R.chart("contrast_gaze" + num(g, 0), cc) << "\n";
      }
    }

    // ---- sweep
    b << "<h2>4. Capture sweep over stage angles (the camera stands in for the eye)</h2>\n";
    if (auto sweep = R.step("sweep", "capture sweep")) {
      const auto& sw = *sweep;
      std::vector<double> angles, focus;
      for (const auto& v : sw.value("angles_deg", nlohmann::json::array())) angles.push_back(v.get<double>());
      for (const auto& v : sw.value("focus_d", nlohmann::json::array())) focus.push_back(v.get<double>());
      std::map<std::tuple<std::string, double, double>, nlohmann::json> by;
      std::set<std::string> ms;
      for (const auto& c : sw.value("captures", nlohmann::json::array())) {
        by[{c.value("method", ""), c.value("angle_deg", 0.0), c.value("focus_d", 0.0)}] = c;
        ms.insert(c.value("method", ""));
      }
      b << "<p>" << by.size() << " photographs in " << num(get(sw, "/seconds"), 1) << " s at exposure " << num(get(sw, "/exposure_us"), 0)
        << " us.</p>\n";
      for (double f : focus) {
        b << "<h3>Camera focused at " << num(f, 2) << " D</h3>\n<table><tr><th>method</th>";
        for (double a : angles) b << "<th>stage " << num(a, 1) << " deg</th>";
        b << "</tr>\n";
        for (const auto& m : ms) {
          b << "<tr><td>" << m << "</td>";
          for (double a : angles) {
            auto it = by.find({m, a, f});
            b << "<td>" << (it == by.end() ? std::string("-") : R.img("captures/" + it->second.value("file", ""), m, 240)) << "</td>";
          }
          b << "</tr>\n";
        }
        b << "</table>\n";
      }
      // Measured contrast against focus from the photographs, per method and angle.
      for (double a : angles) {
        plot::Chart c;
        c.title = "Photograph sharpness vs camera focus, stage " + num(a, 1) + " deg";
        c.x_label = "camera focus (D)";
        c.y_label = "std of the Laplacian (central window)";
        for (const auto& m : ms) {
          plot::Series s;
          s.label = m;
          s.markers = true;
          for (double f : focus)
            if (auto it = by.find({m, a, f}); it != by.end()) {
              s.x.push_back(f);
              s.y.push_back(it->second.value("sharpness", 0.0));
            }
          if (!s.x.empty()) c.series.push_back(s);
        }
        b << R.chart("sweep_sharpness_angle" + num(a, 1), c) << "\n";
      }
    } else {
      b << "<p class=skipped>Skipped: " << esc(R.steps_.back().why) << "</p>\n";
    }

    // ---- streaming
    b << "<h2>5. Streaming (scene frames &rarr; targets &rarr; FRO warm start &rarr; alignment &rarr; panels)</h2>\n";
    if (auto st = R.step("stream", "10 s of streaming")) {
      const auto& s = *st;
      b << "<table><tr><th>elapsed (s)</th><th>produced</th><th>presented</th><th>dropped</th><th>failed</th><th>achieved fps</th>"
           "<th>latency mean / p95 / max (ms)</th><th>solve mean (ms)</th><th>residual mean</th></tr>\n<tr><td>"
        << num(get(s, "/elapsed_s"), 2) << "</td><td>" << s.value("produced", 0) << "</td><td>" << s.value("presented", 0) << "</td><td>"
        << s.value("dropped", 0) << "</td><td>" << s.value("failed", 0) << "</td><td>" << num(get(s, "/achieved_fps"), 2) << "</td><td>"
        << num(get(s, "/latency_ms/mean"), 1) << " / " << num(get(s, "/latency_ms/p95"), 1) << " / " << num(get(s, "/latency_ms/max"), 1)
        << "</td><td>" << num(get(s, "/solve_ms_mean"), 1) << "</td><td>" << num(get(s, "/residual/mean"), 5) << "</td></tr></table>\n";
      if (s.contains("frames")) {
        const nlohmann::json* frames = &s;
        plot::Chart c;
        c.title = "Per-frame latency and solve time";
        c.x_label = "frame";
        c.y_label = "ms";
        plot::Series lat, sol;
        lat.label = "latency source to panels";
        sol.label = "solve";
        for (const auto& f : frames->value("frames", nlohmann::json::array())) {
          lat.x.push_back(f.value("index", 0.0));
          lat.y.push_back(f.value("latency_ms", 0.0));
          sol.x.push_back(f.value("index", 0.0));
          sol.y.push_back(f.value("solve_ms", 0.0));
        }
        if (!lat.x.empty()) c.series = {lat, sol};
        b << R.chart("stream_latency", c) << "\n";
      }
    } else {
      b << "<p class=skipped>Skipped: " << esc(R.steps_.back().why) << "</p>\n";
    }

    std::ostringstream html;
    html << "<!doctype html><html><head><meta charset=utf-8><title>fro bench session</title><style>"
            "body{font-family:sans-serif;max-width:1200px;margin:2em auto}table{border-collapse:collapse;margin:1em 0}"
            "td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}img{max-width:100%}.skipped{color:#a00}"
            ".missing{color:#a00}</style></head><body>\n<h1>fro: simulated bench session</h1>\n";
    if (auto meta = R.step("session", "session")) {
      html << "<p>" << esc(meta->value("started_utc", "")) << " on " << esc(meta->value("machine", "")) << "; rig "
           << esc(meta->value("rig_id", "")) << "; whole session " << num(get(*meta, "/seconds"), 1) << " s.</p>\n";
      R.steps_.pop_back();
    }
    html << "<h2>Steps</h2><table><tr><th>step</th><th>state</th><th>why</th></tr>\n";
    nlohmann::json steps = nlohmann::json::array();
    for (const auto& s : R.steps_) {
      html << "<tr><td>" << esc(s.title) << "</td><td>" << s.state << "</td><td>" << esc(s.why) << "</td></tr>\n";
      steps.push_back({{"step", s.title}, {"state", s.state}, {"why", s.why}});
    }
    html << "</table>\n" << b.str() << "</body></html>\n";
    const std::string path = (fs::path(dir_) / "report.html").string();
    FRO_RETURN_IF_ERROR(write_file_atomic(path, html.str()));
    return nlohmann::json{{"class", "REPORT"}, {"report", path}, {"steps", steps}};
  }

  std::string dir_;
};

}  // namespace
FRO_REGISTER_COMMAND("froctl", ReportCommand);
}  // namespace fro::froctl
