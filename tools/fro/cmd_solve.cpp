// fro solve: decompose a scene into layer images (FRO, RO, LFS or linear blending) and measure them.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "solver/metrics.h"
#include "solver/solution_io.h"
#include "solver/solve.h"
#include "tools/fro/solver_cli.h"

namespace fro {
namespace {

nlohmann::json metrics_json(const solver::MetricsReport& m) {
  nlohmann::json per = nlohmann::json::array();
  for (const auto& g : m.per_gaze)
    per.push_back({{"gaze_deg", g.gaze.theta_x_deg},
                   {"gaze_y_deg", g.gaze.theta_y_deg},
                   {"psnr_db", g.psnr_db},
                   {"fpsnr_db", g.fpsnr_db},
                   {"fpsnr_central_db", g.fpsnr_central_db},
                   {"ssim", g.ssim},
                   {"fssim", g.fssim}});
  return {{"per_gaze", per},
          {"worst_gaze_fpsnr_db", m.worst_gaze_fpsnr_db},
          {"mean_fpsnr_db", m.mean_fpsnr_db},
          {"worst_gaze_fpsnr_central_db", m.worst_gaze_fpsnr_central_db},
          {"mean_fpsnr_central_db", m.mean_fpsnr_central_db},
          {"pupil_samples", m.pupil_samples},
          {"model", "exact"},
          {"focal_depths_d", m.focal_depths_d}};
}

class SolveCommand final : public cli::Command {
 public:
  std::string name() const override { return "solve"; }
  std::string summary() const override { return "Decompose a scene into layer images (fro, ro, lfs, blend) and report metrics"; }
  void declare(cli::Options& o) override {
    o.option("--scene", &scene_, "Scene file (JSON: planes or rgbd)");
    rig_.declare(o, true);
    o.option("--method", &method_, "fro | ro | lfs | blend");
    o.option("--weights", &weights_, "uniform | step | acuity");
    o.option("--model", &model_, "exact | fast");
    o.option("--solver", &solver_, "sart | fista");
    o.option("--iters", &iters_, "Iterations");
    o.option("--relaxation", &relaxation_, "SART's lambda in (0, 2); FISTA's step in (0, 1]");
    o.option("--start", &start_, "auto (linear blending) | zero | half | blend | warm (needs --warm)");
    o.option("--warm", &warm_, "Warm start from this layers folder (a previous solution)");
    o.option("--lfs-views", &lfs_views_, "lfs: pinhole views per side across the eye-box");
    o.option("--eyebox-mm", &eyebox_mm_, "lfs: eye-box width, mm");
    o.option("--metrics-pupil-samples", &metrics_samples_, "Pupil samples per side for the metrics (exact model; 0 skips)");
    o.option("--threads", &threads_, "OpenMP threads (0: all)");
    o.option("--out", &out_, "Output folder: layer_<j>.png, layer_<j>_linear.png, solution.json");
  }
  int run(const cli::Context& ctx) override {
    Result<nlohmann::json> r = compute();
    if (!r.ok()) return cli::fail(ctx, name(), r.status());
    const auto& j = *r;
    std::ostringstream h;
    char line[256];
    std::snprintf(line, sizeof line, "%s / %s / %s: %d iterations (%s) in %.2f s, peak RSS %.0f MB\n",
                  j["summary"]["method"].get<std::string>().c_str(), j["summary"]["model"].get<std::string>().c_str(),
                  j["summary"]["solver"].get<std::string>().c_str(), j["summary"]["iterations"].get<int>(),
                  j["summary"]["termination"].get<std::string>().c_str(), j["time_s"].get<double>(),
                  j["peak_rss_mb"].get<double>());
    h << line;
    if (j.contains("metrics")) {
      for (const auto& g : j["metrics"]["per_gaze"]) {
        std::snprintf(line, sizeof line, "  gaze %6.1f deg  PSNR %6.2f dB  F_PSNR %6.2f dB  F_PSNR(8 deg) %6.2f dB  SSIM %.4f\n",
                      g["gaze_deg"].get<double>(), g["psnr_db"].get<double>(), g["fpsnr_db"].get<double>(),
                      g["fpsnr_central_db"].get<double>(), g["ssim"].get<double>());
        h << line;
      }
      std::snprintf(line, sizeof line, "worst-gaze F_PSNR %.2f dB, mean %.2f dB", j["metrics"]["worst_gaze_fpsnr_db"].get<double>(),
                    j["metrics"]["mean_fpsnr_db"].get<double>());
      h << line;
    }
    h << "\nlayers in " << out_;
    return cli::emit(ctx, j, h.str());
  }

 private:
  Result<nlohmann::json> compute() {
    const auto t0 = std::chrono::steady_clock::now();
    if (scene_.empty()) return InvalidArgument("--scene: required");
    if (out_.empty()) return InvalidArgument("--out: required");
    solver::SolveOptions opt;
    FRO_ASSIGN_OR_RETURN(opt.method, solver::parse_method(method_));
    FRO_ASSIGN_OR_RETURN(opt.model, solver::parse_model_kind(model_));
    FRO_ASSIGN_OR_RETURN(opt.solver, solver::parse_solver_kind(solver_));
    FRO_ASSIGN_OR_RETURN(opt.start, solver::parse_start_kind(start_));
    opt.iterations = iters_;
    opt.relaxation = relaxation_ > 0 ? relaxation_ : (opt.solver == solver::SolverKind::kFista ? 1.0 : 1.0);
    opt.lfs_views_per_side = lfs_views_;
    opt.eyebox_m = eyebox_mm_ / 1000.0;
    opt.threads = threads_;
    if (metrics_samples_ < 0 || metrics_samples_ > 64) return InvalidArgument("--metrics-pupil-samples: must be in [0, 64]");
    solver::ProblemSpec base;
    FRO_ASSIGN_OR_RETURN(base.weights, solver::parse_weight_kind(weights_));
    FRO_ASSIGN_OR_RETURN(solver::ProblemSpec spec, rig_.build(base));
    FRO_ASSIGN_OR_RETURN(solver::Scene scene, solver::load_scene(scene_));
    if (!warm_.empty()) {
      FRO_ASSIGN_OR_RETURN(opt.warm_start, solver::read_layers(warm_, static_cast<int>(spec.stack.layers.size())));
      if (opt.start == solver::StartKind::kAuto) opt.start = solver::StartKind::kWarm;
    }
    FRO_RETURN_IF_ERROR(solver::validate(opt));
    spec.focal_depths_d = solver::resolve_focal_depths(spec, &scene);
    const double cpu0 = solver_cli::cpu_seconds();
    FRO_ASSIGN_OR_RETURN(solver::SolveResult res, solver::solve(scene, spec, opt));
    const double solve_cpu_s = solver_cli::cpu_seconds() - cpu0;
    FRO_RETURN_IF_ERROR(solver::write_layers(out_, res.layers));
    nlohmann::json j = {{"class", "SOLVE"}, {"out", out_}, {"time_s", res.summary.time_s}, {"cpu_s", solve_cpu_s}};
    nlohmann::json paths = nlohmann::json::array();
    for (size_t k = 0; k < res.layers.size(); ++k)
      paths.push_back((std::filesystem::path(out_) / ("layer_" + std::to_string(k) + ".png")).string());
    j["layers"] = paths;
    j["summary"] = solver::to_json(res.summary);
    nlohmann::json sol = solver::solution_json(spec, opt, res.summary);
    if (metrics_samples_ > 0) {
      FRO_ASSIGN_OR_RETURN(solver::MetricsReport m, solver::evaluate_layers(res.layers, scene, spec, metrics_samples_));
      j["metrics"] = metrics_json(m);
      sol["metrics"] = j["metrics"];
    }
    j["peak_rss_mb"] = solver_cli::peak_rss_mb();
    j["total_time_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    sol["scene"] = std::filesystem::absolute(scene_).string();
    sol["peak_rss_mb"] = j["peak_rss_mb"];
    // Last, so a folder with solution.json is a complete one.
    FRO_RETURN_IF_ERROR(solver::write_solution_json(out_, sol));
    return j;
  }

  std::string scene_, method_ = "fro", weights_ = "step", model_ = "exact", solver_ = "sart", start_ = "auto", warm_, out_;
  solver_cli::RigFlags rig_;
  int iters_ = 100, lfs_views_ = 5, metrics_samples_ = 11, threads_ = 0;
  double relaxation_ = 1.0, eyebox_mm_ = 10.0;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", SolveCommand);
}  // namespace fro
