// fro render-retina: the perceived retinal image of layer images for one eye state.
#include <cstdio>
#include <filesystem>

#include "solver/render.h"
#include "solver/solution_io.h"
#include "tools/fro/solver_cli.h"

namespace fro {
namespace {

class RenderRetinaCommand final : public cli::Command {
 public:
  std::string name() const override { return "render-retina"; }
  std::string summary() const override { return "Render the perceived retinal image of a layers folder for one gaze and focus"; }
  void declare(cli::Options& o) override {
    o.option("--layers", &layers_, "Layers folder (layer_<j>_linear.png; solution.json gives the rig if present)");
    rig_.declare(o, false);
    o.option("--gaze-deg", &gaze_, "Horizontal gaze, degrees");
    o.option("--gaze-y-deg", &gaze_y_, "Vertical gaze, degrees");
    o.option("--focus-d", &focus_, "Focus of the eye, diopters");
    o.option("--pupil-samples", &samples_, "Pupil samples per side");
    o.option("--out", &out_, "Output PNG (8-bit, display-encoded gamma 2.2)");
    o.flag("--linear", &linear_, "Write 16-bit linear instead");
  }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> r = compute();
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    char line[256];
    std::snprintf(line, sizeof line, "retinal image %dx%d over %.1fx%.1f deg -> %s", (*r)["res"][0].get<int>(),
                  (*r)["res"][1].get<int>(), (*r)["fov_deg"][0].get<double>(), (*r)["fov_deg"][1].get<double>(), out_.c_str());
    return cli::emit(ctx, *r, line);
  }

 private:
  Result<nlohmann::json> compute() {
    if (layers_.empty()) return InvalidArgument("--layers: required");
    if (out_.empty()) return InvalidArgument("--out: required");
    solver::ProblemSpec base;
    if (std::filesystem::exists(std::filesystem::path(layers_) / "solution.json")) {
      FRO_ASSIGN_OR_RETURN(base, solver::read_solution_problem(layers_));
    }
    FRO_ASSIGN_OR_RETURN(solver::ProblemSpec spec, rig_.build(base));
    FRO_ASSIGN_OR_RETURN(auto layers, solver::read_layers(layers_, static_cast<int>(spec.stack.layers.size())));
    FRO_ASSIGN_OR_RETURN(cv::Mat img, solver::render_retina(layers, spec.stack, spec.eye, {gaze_, gaze_y_}, focus_, spec.retina, samples_));
    FRO_RETURN_IF_ERROR(linear_ ? solver::write_png_linear16(out_, img) : solver::write_png_display(out_, img));
    return nlohmann::json{{"class", "RETINA"},
                          {"out", out_},
                          {"res", {spec.retina.width, spec.retina.height}},
                          {"fov_deg", {spec.retina.fov_x_deg, spec.retina.fov_y_deg}},
                          {"gaze_deg", gaze_},
                          {"gaze_y_deg", gaze_y_},
                          {"focus_d", focus_},
                          {"pupil_samples", samples_},
                          {"encoding", linear_ ? "linear16" : "gamma2.2_8bit"}};
  }

  std::string layers_, out_;
  solver_cli::RigFlags rig_;
  double gaze_ = 0, gaze_y_ = 0, focus_ = 1.0;
  int samples_ = 11;
  bool linear_ = false;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", RenderRetinaCommand);
}  // namespace fro
