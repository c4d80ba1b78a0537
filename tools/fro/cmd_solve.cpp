// fro solve: decompose a scene into layer images (FRO, RO, LFS or linear blending) and measure them.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

#include "solver/adaptive.h"
#include "solver/metrics.h"
#include "solver/presets.h"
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
    o.option("--preset", &preset_,
             "realtime | balanced | reference: a point on the measured speed/quality front (docs/PERFORMANCE.md); "
             "the flags below override it");
    o.option("--adaptive", &adaptive_,
             "auto | on | off: derive the problem from the scene (docs/PERFORMANCE.md). on: focal depths, pupil "
             "samples, empty views, empty tiles, acuity rows; auto (default): every focal depth, pupil samples from "
             "the blur but at least 4 per side (the exact model; the fast model keeps its sampling), the full pupil "
             "sampling for a scene covering less than half the field, empty views, empty tiles (SART with the fast "
             "model: lossless), and with acuity weights the lightest rows (together <= 8 % of the weight) left out");
    o.option("--method", &method_, "fro | ro | lfs | blend");
    o.option("--weights", &weights_, "uniform | step | acuity (default step)");
    o.option("--min-row-weight", &min_row_weight_,
             "Drop the retinal rows whose weight is below this from the solve (acuity weights: 0.01 keeps about the "
             "central 14 deg); the metrics still weigh every row. 0 (default): keep them all");
    o.option("--model", &model_, "exact | fast (default exact)");
    o.option("--solver", &solver_, "sart | fista (default sart)");
    o.option("--targets", &targets_,
             "exact | fast: target retinal images traced (default) or from the fast model's blur + warp per scene plane");
    o.option("--iters", &iters_, "Iterations (default 100)");
    o.option("--relaxation", &relaxation_, "SART's lambda in (0, 2); FISTA's step in (0, 1]");
    o.option("--prior-weight", &prior_weight_,
             "Pull toward the start layers (Tikhonov mu, >= 0; 0: the paper's plain SART). Holds the layer pixels that "
             "only the rim of the foveas sees (docs/REPRODUCTION.md)");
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
    std::optional<solver::Preset> preset;
    if (!preset_.empty()) {
      FRO_ASSIGN_OR_RETURN(solver::Preset p, solver::parse_preset(preset_));
      preset = p;
    }
    if (adaptive_ != "auto" && adaptive_ != "on" && adaptive_ != "off")
      return InvalidArgument("--adaptive: expected auto, on or off, got '" + adaptive_ + "'");
    solver::SolveOptions opt;
    solver::ProblemSpec base;
    // The preset first (onto the rig file's problem), then every flag given explicitly.
    FRO_ASSIGN_OR_RETURN(solver::ProblemSpec spec, rig_.build(base, [&](solver::ProblemSpec* s) {
      if (preset) solver::apply_preset(*preset, s, &opt);
    }));
    FRO_ASSIGN_OR_RETURN(opt.method, solver::parse_method(method_));
    if (!model_.empty() || !preset) {
      FRO_ASSIGN_OR_RETURN(opt.model, solver::parse_model_kind(model_.empty() ? "exact" : model_));
    }
    if (!solver_.empty() || !preset) {
      FRO_ASSIGN_OR_RETURN(opt.solver, solver::parse_solver_kind(solver_.empty() ? "sart" : solver_));
    }
    if (!weights_.empty() || !preset) {
      FRO_ASSIGN_OR_RETURN(spec.weights, solver::parse_weight_kind(weights_.empty() ? "step" : weights_));
    }
    if (iters_ >= 0 || !preset) opt.iterations = iters_ >= 0 ? iters_ : 100;
    FRO_ASSIGN_OR_RETURN(opt.start, solver::parse_start_kind(start_));
    if (!targets_.empty() || !preset) {
      FRO_ASSIGN_OR_RETURN(opt.targets, solver::parse_target_kind(targets_.empty() ? "exact" : targets_));
    }
    opt.relaxation = relaxation_;
    opt.prior_weight = prior_weight_;
    if (!min_row_weight_.empty()) {
      FRO_ASSIGN_OR_RETURN(spec.weight_params.min_row_weight, cli::parse_number(min_row_weight_, "--min-row-weight"));
    }
    opt.lfs_views_per_side = lfs_views_;
    opt.eyebox_m = eyebox_mm_ / 1000.0;
    opt.threads = threads_;
    if (metrics_samples_ < 0 || metrics_samples_ > 64) return InvalidArgument("--metrics-pupil-samples: must be in [0, 64]");
    FRO_ASSIGN_OR_RETURN(solver::Scene scene, solver::load_scene(scene_));
    if (!warm_.empty()) {
      FRO_ASSIGN_OR_RETURN(opt.warm_start, solver::read_layers(warm_, static_cast<int>(spec.stack.layers.size())));
      if (opt.start == solver::StartKind::kAuto) opt.start = solver::StartKind::kWarm;
    }
    FRO_RETURN_IF_ERROR(solver::validate(opt));
    FRO_RETURN_IF_ERROR(solver::validate(spec));
    spec.focal_depths_d = solver::resolve_focal_depths(spec, &scene);
    // What is solved: the full problem, or the one derived from the scene.
    solver::ProblemSpec solved = spec;
    solver::SolveOptions solved_options = opt;  // the plan's: it may skip empty tiles
    std::optional<solver::AdaptivePlan> plan;
    if (adaptive_ != "off") {
      const solver::AdaptiveOptions ao = adaptive_ == "auto" ? solver::auto_adaptive_options() : solver::AdaptiveOptions{};
      FRO_ASSIGN_OR_RETURN(solver::AdaptivePlan p, solver::plan_adaptive(scene, spec, opt, ao));
      solved = p.spec;
      solved_options = p.options;
      plan = std::move(p);
    }
    const double cpu0 = solver_cli::cpu_seconds();
    FRO_ASSIGN_OR_RETURN(solver::SolveResult res, solver::solve(scene, solved, solved_options));
    const double solve_cpu_s = solver_cli::cpu_seconds() - cpu0;
    FRO_RETURN_IF_ERROR(solver::write_layers(out_, res.layers));
    nlohmann::json j = {{"class", "SOLVE"}, {"out", out_}, {"time_s", res.summary.time_s}, {"cpu_s", solve_cpu_s}};
    nlohmann::json paths = nlohmann::json::array();
    for (size_t k = 0; k < res.layers.size(); ++k)
      paths.push_back((std::filesystem::path(out_) / ("layer_" + std::to_string(k) + ".png")).string());
    j["layers"] = paths;
    j["summary"] = solver::to_json(res.summary);
    j["preset"] = preset ? solver::describe(*preset) : nlohmann::json(nullptr);
    j["adaptive"] = plan ? plan->to_json() : nlohmann::json(nullptr);
    // The full problem, so that --rig solution.json and --warm reproduce the same request.
    nlohmann::json sol = solver::solution_json(spec, solved_options, res.summary);
    sol["preset"] = j["preset"];
    sol["adaptive"] = j["adaptive"];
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

  // Empty / -1: not given (the preset's value, or the default named in the help).
  std::string scene_, method_ = "fro", weights_, min_row_weight_, model_, solver_, start_ = "auto", warm_, out_, preset_, adaptive_ = "auto",
              targets_;
  solver_cli::RigFlags rig_;
  int iters_ = -1, lfs_views_ = 5, metrics_samples_ = 11, threads_ = 0;
  double relaxation_ = 1.0, eyebox_mm_ = 10.0, prior_weight_ = 0.0;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", SolveCommand);
}  // namespace fro
