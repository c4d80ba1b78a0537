// fro pupil-swim: the paper's Eq. (1), the traced geometry, and the resolution they leave.
#include <cstdio>
#include <sstream>

#include "optics/pupil_swim.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"
#include "tools/plot/plot.h"

namespace fro {
namespace {

class PupilSwimCommand final : public cli::Command {
 public:
  std::string name() const override { return "pupil-swim"; }
  std::string summary() const override { return "Pupil swim (Eq. 1 and traced) and the highest reconstructable frequency"; }
  void declare(cli::Options& o) override {
    o.option("--fov-deg", &fov_, "Layer field of view, WxH degrees");
    o.option("--res", &res_, "Layer resolution, WxH pixels");
    o.option("--layers-d", &layers_, "The two layer depths d1,d2 in diopters (0 = infinity)");
    o.option("--axis-mm", &axis_mm_, "Rotation-axis distance r behind the pupil, mm");
    o.option("--gaze-deg", &gaze_x_, "Horizontal gaze theta_x, degrees (positive looks right)");
    o.option("--gaze-y-deg", &gaze_y_, "Vertical gaze theta_y, degrees (positive looks up)");
    o.option("--map", &map_path_, "Also draw the resolution-loss map over (theta_x, theta_y) to this PNG");
    o.option("--map-max-deg", &map_max_, "Half-extent of the map's gaze axes, degrees");
    o.option("--compare-max-deg", &compare_max_,
             "Also report the largest |Eq. 1 - traced| over gazes in [-M, M]^2 (121 x 121 grid)");
  }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> out = compute();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    std::ostringstream human;
    const auto& j = *out;
    char line[256];
    std::snprintf(line, sizeof line, "dphi (Eq. 1)   x %.5f deg  y %.5f deg\n", j["dphi_x_deg"].get<double>(), j["dphi_y_deg"].get<double>());
    human << line;
    std::snprintf(line, sizeof line, "dphi (traced)  x %.5f deg  y %.5f deg\n", j["exact_dphi_x_deg"].get<double>(), j["exact_dphi_y_deg"].get<double>());
    human << line;
    std::snprintf(line, sizeof line, "max frequency  x %.3f of %.3f cpd  y %.3f of %.3f cpd\n", j["max_cpd_x"].get<double>(),
                  j["nominal_cpd_x"].get<double>(), j["max_cpd_y"].get<double>(), j["nominal_cpd_y"].get<double>());
    human << line;
    std::snprintf(line, sizeof line, "resolution kept %.1f %%", 100.0 * j["resolution_loss"].get<double>());
    human << line;
    return cli::emit(ctx, j, human.str());
  }

 private:
  Result<nlohmann::json> compute() {
    FRO_ASSIGN_OR_RETURN(auto fov, cli::parse_pair(fov_, "--fov-deg"));
    FRO_ASSIGN_OR_RETURN(auto res, cli::parse_size(res_, "--res"));
    FRO_ASSIGN_OR_RETURN(auto depths, cli::parse_list(layers_, "--layers-d"));
    if (depths.size() != 2) return InvalidArgument("--layers-d: pupil swim takes exactly two layers, got " + std::to_string(depths.size()));
    optics::ImageSampling sampling{res.first, res.second, fov.first, fov.second};
    FRO_RETURN_IF_ERROR(optics::validate(sampling, "--fov-deg/--res"));
    optics::PupilSwimInput in{depths[0], depths[1], axis_mm_ / 1000.0, {gaze_x_, gaze_y_}};
    if (std::isnan(axis_mm_) || axis_mm_ < 0) return InvalidArgument("--axis-mm must be >= 0");
    FRO_ASSIGN_OR_RETURN(optics::ResolutionReport rep, optics::resolution_report(in, sampling));
    nlohmann::json j = {
        {"class", "PUPIL_SWIM"},
        {"fov_deg", {fov.first, fov.second}},
        {"res", {res.first, res.second}},
        {"layers_d", depths},
        {"axis_mm", axis_mm_},
        {"gaze_deg", {gaze_x_, gaze_y_}},
        {"dphi_x_deg", rep.closed_form.dphi_x_deg},
        {"dphi_y_deg", rep.closed_form.dphi_y_deg},
        {"exact_dphi_x_deg", rep.traced.dphi_x_deg},
        {"exact_dphi_y_deg", rep.traced.dphi_y_deg},
        {"nominal_cpd_x", rep.nominal_cpd_x},
        {"nominal_cpd_y", rep.nominal_cpd_y},
        {"max_cpd_x", rep.max_cpd_x},
        {"max_cpd_y", rep.max_cpd_y},
        {"resolution_loss", rep.resolution_loss},
    };
    if (compare_max_ > 0) {
      FRO_ASSIGN_OR_RETURN(optics::ClosedFormError e, optics::compare_closed_form_with_traced(in, compare_max_, 121));
      j["closed_vs_traced"] = {{"max_gaze_deg", compare_max_},
                               {"max_abs_diff_x_deg", e.max_abs_diff_x_deg},
                               {"at_x_gaze_deg", {e.at_x.theta_x_deg, e.at_x.theta_y_deg}},
                               {"max_abs_diff_y_deg", e.max_abs_diff_y_deg},
                               {"at_y_gaze_deg", {e.at_y.theta_x_deg, e.at_y.theta_y_deg}}};
    }
    if (!map_path_.empty()) {
      FRO_ASSIGN_OR_RETURN(optics::LossMap map, optics::resolution_loss_map(in, sampling, map_max_, map_max_, 121, 121));
      plot::HeatMap hm;
      hm.title = "Resolution kept under pupil swim (r = " + std::to_string(axis_mm_).substr(0, 5) + " mm)";
      hm.x_label = "theta_x (deg)";
      hm.y_label = "theta_y (deg)";
      hm.value_label = "f / f0";
      hm.x = map.theta_x_deg;
      hm.y = map.theta_y_deg;
      hm.value = map.loss;
      hm.cell_px = 4;
      FRO_ASSIGN_OR_RETURN(cv::Mat img, plot::render_heat_map(hm));
      FRO_RETURN_IF_ERROR(plot::write_png(map_path_, img));
      j["map"] = map_path_;
    }
    return j;
  }

  std::string fov_ = "38x19", res_ = "700x350", layers_ = "1.0,0.4", map_path_;
  double axis_mm_ = 12.5, gaze_x_ = 10.0, gaze_y_ = 0.0, map_max_ = 30.0, compare_max_ = 0.0;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", PupilSwimCommand);
}  // namespace fro
