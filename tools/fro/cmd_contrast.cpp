// fro contrast: the contrast-ratio curve of a layers folder against accommodation, and its peak.
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "solver/contrast.h"
#include "solver/solution_io.h"
#include "tools/fro/solver_cli.h"
#include "tools/plot/plot.h"

namespace fro {
namespace {

class ContrastCommand final : public cli::Command {
 public:
  std::string name() const override { return "contrast"; }
  std::string summary() const override { return "Contrast-ratio curve against accommodation (focus 0-2 D) and its peak depth"; }
  void declare(cli::Options& o) override {
    o.option("--scene", &scene_, "Scene file the layers were solved for");
    o.option("--layers", &layers_, "Layers folder (solution.json gives the rig if present)");
    rig_.declare(o, false);
    o.option("--gaze-deg", &gazes_, "Gaze(s), degrees: one value, a list or FROM:TO:STEP");
    o.option("--focus-range-d", &range_, "Focus sweep FROM:TO:STEP diopters");
    o.option("--band-cpd", &band_, "Frequency band MIN,MAX cycles per degree");
    o.option("--window-deg", &window_, "Central window around the gaze axis, degrees");
    o.option("--target-d", &target_, "Depth of the target plane (default: the scene's nearest plane)");
    o.option("--pupil-samples", &samples_, "Pupil samples per side");
    o.option("--out", &out_, "Plot PNG");
  }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> r = compute();
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    std::ostringstream h;
    for (const auto& c : (*r)["curves"]) {
      char line[160];
      std::snprintf(line, sizeof line, "gaze %6.1f deg: peak at %.3f D (ratio %.3f), target %.3f D\n", c["gaze_deg"].get<double>(),
                    c["peak_d"].get<double>(), c["peak_ratio"].get<double>(), c["target_depth_d"].get<double>());
      h << line;
    }
    if (!out_.empty()) h << "plot: " << out_;
    return cli::emit(ctx, *r, h.str());
  }

 private:
  Result<nlohmann::json> compute() {
    if (scene_.empty()) return InvalidArgument("--scene: required");
    if (layers_.empty()) return InvalidArgument("--layers: required");
    solver::ProblemSpec base;
    if (std::filesystem::exists(std::filesystem::path(layers_) / "solution.json")) {
      FRO_ASSIGN_OR_RETURN(base, solver::read_solution_problem(layers_));
    }
    FRO_ASSIGN_OR_RETURN(solver::ProblemSpec spec, rig_.build(base));
    FRO_ASSIGN_OR_RETURN(solver::Scene scene, solver::load_scene(scene_));
    FRO_ASSIGN_OR_RETURN(auto layers, solver::read_layers(layers_, static_cast<int>(spec.stack.layers.size())));
    solver::ContrastOptions o;
    o.pupil_samples = samples_;
    o.window_deg = window_;
    if (!target_.empty()) {
      FRO_ASSIGN_OR_RETURN(o.target_depth_d, cli::parse_number(target_, "--target-d"));
    }
    {
      const size_t a = range_.find(':'), b = range_.rfind(':');
      if (a == std::string::npos || a == b) return InvalidArgument("--focus-range-d: expected FROM:TO:STEP, got '" + range_ + "'");
      FRO_ASSIGN_OR_RETURN(o.focus_min_d, cli::parse_number(range_.substr(0, a), "--focus-range-d"));
      FRO_ASSIGN_OR_RETURN(o.focus_max_d, cli::parse_number(range_.substr(a + 1, b - a - 1), "--focus-range-d"));
      FRO_ASSIGN_OR_RETURN(o.focus_step_d, cli::parse_number(range_.substr(b + 1), "--focus-range-d"));
    }
    {
      FRO_ASSIGN_OR_RETURN(auto band, cli::parse_list(band_, "--band-cpd"));
      if (band.size() != 2) return InvalidArgument("--band-cpd: expected MIN,MAX");
      o.band_min_cpd = band[0];
      o.band_max_cpd = band[1];
    }
    FRO_ASSIGN_OR_RETURN(auto gazes, cli::parse_range_or_list(gazes_, "--gaze-deg"));
    nlohmann::json curves = nlohmann::json::array();
    plot::Chart chart;
    chart.title = "Contrast ratio, band " + band_ + " cpd";
    chart.x_label = "focus of the eye (D)";
    chart.y_label = "contrast ratio";
    for (double g : gazes) {
      FRO_ASSIGN_OR_RETURN(solver::ContrastCurve c, solver::contrast_curve(layers, scene, spec, {g, 0}, o));
      curves.push_back({{"gaze_deg", g}, {"target_depth_d", c.target_depth_d}, {"peak_d", c.peak_d}, {"peak_ratio", c.peak_ratio},
                        {"focus_d", c.focus_d}, {"ratio", c.ratio}});
      char label[64];
      std::snprintf(label, sizeof label, "gaze %.0f deg", g);
      chart.series.push_back({label, c.focus_d, c.ratio});
      if (chart.vertical_markers.empty()) chart.vertical_markers.push_back(c.target_depth_d);
    }
    nlohmann::json j = {{"class", "CONTRAST"},
                        {"band_cpd", {o.band_min_cpd, o.band_max_cpd}},
                        {"window_deg", o.window_deg},
                        {"pupil_samples", o.pupil_samples},
                        {"curves", curves},
                        {"gaze_deg", curves[0]["gaze_deg"]},
                        {"peak_d", curves[0]["peak_d"]},
                        {"target_depth_d", curves[0]["target_depth_d"]}};
    if (!out_.empty()) {
      FRO_ASSIGN_OR_RETURN(cv::Mat img, plot::render_chart(chart));
      FRO_RETURN_IF_ERROR(plot::write_png(out_, img));
      j["plot"] = out_;
    }
    return j;
  }

  std::string scene_, layers_, out_, gazes_ = "0", range_ = "0:2:0.05", band_ = "1,2", target_;
  solver_cli::RigFlags rig_;
  double window_ = 8.0;
  int samples_ = 11;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", ContrastCommand);
}  // namespace fro
