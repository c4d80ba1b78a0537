// fro bench: the issue-4 benchmark cases, ours and the assembled-matrix baseline side by side in one
// run, each time with its quality (worst-gaze F_PSNR, exact model) and peak resident memory.
//
//   offline        2 layers 700x350 at 1.0/0.4 D; retina 1200x600 over 38x19 deg; 5 focal depths x
//                  7 gazes (-15..15 deg); step weights; 100 SART iterations; the fast model
//   offline_exact  the same with the exact model (the baseline's figures are shared, run once)
//   realtime       retina 700x350; 5 iterations; 35 views; warm start from the previous frame of a
//                  moving scene; the fast model
//   adaptive       --adaptive against the full model on the four scenes of the issue (one plane, an
//                  object on 10 % of the field, full-field RGB-D, a sequence where a small region
//                  changes), at --adaptive-size (quarter, half or full of the offline size)
#include <algorithm>
#include <optional>
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "core/atomic_file.h"
#include "core/host_probe.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/baseline/harness.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro {
namespace {

using solver::baseline::OfflineReport;
using solver::baseline::RealtimeReport;
using solver::baseline::SideReport;

double mb(std::uint64_t bytes) { return static_cast<double>(bytes) / (1024.0 * 1024.0); }

nlohmann::json side_json(const SideReport& s, bool measured) {
  nlohmann::json j = {{"model", s.model_name},     {"model_s", s.model_s},       {"iterations_s", s.iterations_s},
                      {"targets_s", s.targets_s},  {"time_s", s.time_s()},       {"cpu_s", s.cpu_s},       {"rows", s.rows},
                      {"cols", s.cols},            {"model_mb", mb(s.model_bytes)}, {"peak_rss_mb", mb(s.peak_rss_bytes)}};
  if (s.entries > 0) j["entries"] = s.entries;
  if (!s.residual_history.empty()) {
    j["residual_first"] = s.residual_history.front();
    j["residual_last"] = s.residual_history.back();
  }
  if (measured) {
    j["worst_gaze_fpsnr_db"] = s.quality.worst_gaze_fpsnr_db;
    j["mean_fpsnr_db"] = s.quality.mean_fpsnr_db;
    j["worst_gaze_fpsnr_central_db"] = s.quality.worst_gaze_fpsnr_central_db;
  }
  return j;
}

class BenchCommand final : public cli::Command {
 public:
  std::string name() const override { return "bench"; }
  std::string summary() const override {
    return "Benchmark cases (offline, offline_exact, realtime): ours against the assembled-matrix baseline, with quality";
  }
  void declare(cli::Options& o) override {
    o.option("--case", &case_, "offline | offline_exact | realtime | adaptive | all (all = the first three)");
    o.option("--adaptive-size", &adaptive_size_, "adaptive: quarter (layers 175x88, retina 300x150) | half (350x175, 600x300) | full");
    o.option("--model", &model_, "adaptive: exact | fast");
    o.option("--targets", &targets_, "exact | fast: how our side renders the target retinal images (the baseline's are traced)");
    o.option("--adaptive-scenes", &adaptive_scenes_,
             "adaptive: scenes to run, a list of single_plane, object_10pct_on_black, full_field_rgbd, small_change_sequence (default all)");
    o.option("--adaptive-choices", &adaptive_choices_,
             "adaptive: what the plan may choose, a list of focal, samples, views, tiles (default all; to attribute a loss), or auto (fro solve's default)");
    o.option("--adaptive-min-samples", &adaptive_min_samples_,
             "adaptive: pupil samples per side never below this (0: the choices' own); with --adaptive-samples-per-blur 0.01 "
             "it sets the count (a sweep)");
    o.option("--adaptive-samples-per-blur", &adaptive_samples_per_blur_,
             "adaptive: pupil samples per blur diameter in layer pixels (0: the choices' own)");
    o.option("--iterations", &iterations_, "adaptive: SART iterations (default 30); numerics: default 1000");
    o.option("--scene", &scene_, "offline scene: rgbd (full-field RGB-D, 0.4-1.0 D) | plane (0.7 D) | object (10 % on black)");
    o.option("--frames", &frames_, "realtime: frames of the moving scene (the first only seeds the warm start)");
    o.option("--baseline-frames", &baseline_frames_, "realtime: warm frames timed for the (slow) baseline");
    o.option("--realtime-start", &realtime_start_,
             "realtime: warm (each frame from the previous frame's layers, the issue's case) | blend (each frame from its "
             "own linear blending, both sides) | patched (the previous layers, the frame's own blending where the "
             "blending changed: solver::patched_warm_start, both sides)");
    o.option("--realtime-patch-margin", &realtime_patch_margin_,
             "realtime, --realtime-start patched: layer pixels the changed region grows by (default 2)");
    o.option("--prior-weight", &prior_weight_,
             "ours: SART's pull toward the start layers (fro solve --prior-weight; 0: the paper's plain SART, as the baseline)");
    o.option("--threads", &threads_, "OpenMP threads for ours (0: the runtime's default); the baseline is single-threaded");
    o.option("--eval-pupil-samples", &eval_samples_, "pupil samples per side for the exact-model quality figures");
    o.option("--eval-retina", &eval_retina_, "retina WxH for the quality figures (exact model); 'solve' = the solve's");
    o.flag("--grey", &grey_, "grey (one-channel) scenes instead of colour");
    o.flag("--no-baseline", &no_baseline_, "skip the assembled-matrix baseline");
    o.flag("--no-quality", &no_quality_, "skip the quality figures (exact-model evaluation is slow)");
    o.option("--skip-unchanged", &skip_unchanged_text_,
             "realtime: on (default) | off. on: each warm frame updates only the layer pixels its changed target rows see "
             "(block-coordinate SART, SolveOptions::skip_unchanged; needs --targets fast, else every frame says why not)");
    o.option("--seed-iterations", &seed_iterations_,
             "realtime: iterations of the (untimed) seed frame before the stream starts (default 0: the frame's own 5); "
             "a converged background, as a stream that has run for a while has");
    o.option("--settle-frames", &settle_frames_,
             "realtime, --skip-unchanged: frames a changed row stays in the block (default 8; 1: only the frame it changed in)");
    o.option("--refresh-share", &refresh_share_,
             "realtime, --skip-unchanged: the share of every view's rows each frame refreshes besides the changed ones, "
             "cycling over the rows (default 0.0625; 0: only the changed)");
    o.option("--repeats", &repeats_,
             "offline, offline_exact, realtime: time ours this many times in the one process (each run afresh) and report the "
             "middle run by time, for an even count the slower of the two middle ones; the goal is judged on it, and every "
             "run's figure is listed (time_s_runs / solves_per_s_runs). The baseline runs once");
    o.option("--out", &out_, "also write the JSON to this file (atomically)");
    o.flag("--no-host-probe", &no_host_probe_,
           "skip the host probe (multiply-add, memory-read and dependent-load rates before and after the cases, about 0.5 s each: "
           "what the shared host gave at the time, reported as \"host\")");
  }
  int run(const cli::Context& ctx) override {
    // The --out file's folder first: a bad path fails now, not after the cases' minutes.
    if (const std::string folder = std::filesystem::path(out_).parent_path().string(); !folder.empty()) {
      Status st = make_folder(folder, "--out");
      if (!st.ok()) return cli::fail(ctx, name(), st);
    }
    Result<nlohmann::json> out = compute();
    if (!out.ok()) return cli::fail(ctx, name(), out.status());
    if (!out_.empty()) {
      Status st = write_file_atomic(out_, out->dump(2) + "\n");
      if (!st.ok()) return cli::fail(ctx, name(), st);
    }
    return cli::emit(ctx, *out, human(*out));
  }

 private:
  static solver::ProblemSpec offline_spec() {
    solver::ProblemSpec s;  // defaults are the paper's system 2: 700x350 layers at 1.0/0.4 D, 1200x600 retina
    s.stack = optics::LayerStack::paper_system2();
    s.retina = {1200, 600, 38.0, 19.0};
    s.gazes = solver::ProblemSpec::horizontal_gazes(-15, 15, 5);
    s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
    s.pupil_samples = 11;
    s.weights = solver::WeightKind::kStep;
    return s;
  }
  solver::SolveOptions options(solver::ModelKind model, int iterations) const {
    solver::SolveOptions o;
    o.method = solver::Method::kFro;
    o.model = model;
    o.solver = solver::SolverKind::kSart;
    o.iterations = iterations;
    o.threads = threads_;
    o.prior_weight = prior_weight_;
    o.targets = targets_ == "fast" ? solver::TargetKind::kFast : solver::TargetKind::kExact;
    return o;
  }

  Result<solver::Scene> offline_scene() const {
    const solver::baseline::SceneGeometry g = geometry();
    if (scene_ == "rgbd") return solver::baseline::full_field_rgbd(g, 0.4, 1.0);
    if (scene_ == "plane") return solver::baseline::single_plane(g, 0.7);
    if (scene_ == "object") return solver::baseline::object_on_black(g, 0.7, 0.10);
    return InvalidArgument("--scene: expected rgbd|plane|object, got '" + scene_ + "'");
  }

  Result<solver::baseline::QualityOptions> quality() const {
    solver::baseline::QualityOptions q;
    q.pupil_samples = eval_samples_;
    if (eval_retina_ != "solve") {
      FRO_ASSIGN_OR_RETURN(auto size, cli::parse_size(eval_retina_, "--eval-retina"));
      q.retina = optics::ImageSampling{size.first, size.second, 38.0, 19.0};
    }
    return q;
  }
  solver::baseline::SceneGeometry geometry() const {
    solver::baseline::SceneGeometry g;
    g.grey = grey_;
    return g;
  }

  nlohmann::json offline_json(const std::string& case_name, const OfflineReport& r, double goal_s, double goal_mb) const {
    const bool q = !no_quality_;
    nlohmann::json j = {{"name", case_name},
                        {"time_s", r.ours.time_s()},
                        {"peak_rss_mb", mb(r.ours.peak_rss_bytes)},
                        {"goal_time_s", goal_s},
                        {"goal_peak_rss_mb", goal_mb},
                        {"focal_depths_d", r.focal_depths_d},
                        {"ours", side_json(r.ours, q)}};
    j["goal_met"] = r.ours.time_s() < goal_s && (r.ours.peak_rss_bytes == 0 || mb(r.ours.peak_rss_bytes) < goal_mb);
    j["repeats"] = r.ours_runs_time_s.size();
    j["time_s_runs"] = r.ours_runs_time_s;
    j["goal_met_runs"] = std::count_if(r.ours_runs_time_s.begin(), r.ours_runs_time_s.end(), [&](double t) { return t < goal_s; });
    j["runs_identical"] = r.ours_runs_identical;
    if (q) j["worst_gaze_fpsnr_db"] = r.ours.quality.worst_gaze_fpsnr_db;
    if (r.baseline_ran) {
      j["baseline_time_s"] = r.baseline.time_s();
      j["speedup"] = r.baseline.time_s() / r.ours.time_s();
      j["baseline_peak_rss_mb"] = mb(r.baseline.peak_rss_bytes);
      if (q) j["baseline_worst_gaze_fpsnr_db"] = r.baseline.quality.worst_gaze_fpsnr_db;
      j["baseline"] = side_json(r.baseline, q);
      j["baseline"]["retina"] = {r.baseline_retina.width, r.baseline_retina.height};
      j["baseline"]["size"] = r.baseline_note.empty() ? "full" : "reduced: " + r.baseline_note;
    }
    return j;
  }

  static nlohmann::json host_json(const HostProbe& p) {
    return {{"fma_gflops_one_thread", p.fma_gflops_one_thread}, {"fma_gflops_all_threads", p.fma_gflops_all_threads},
            {"threads", p.threads}, {"read_gbps_one_thread", p.read_gbps_one_thread}, {"chase_ns", p.chase_ns},
            {"parallel_region_us", p.parallel_region_us}, {"probe_s", p.seconds}};
  }

  // An environment variable's value as the report gives it: null where it is unset (or empty).
  static nlohmann::json string_or_null(const std::string& s) { return s.empty() ? nlohmann::json() : nlohmann::json(s); }

  // The cases, with the host's state before and after them (core/host_probe.h says why).
  Result<nlohmann::json> compute() {
    std::optional<HostProbe> before;
    if (!no_host_probe_) {
      FRO_ASSIGN_OR_RETURN(before, probe_host());
    }
    FRO_ASSIGN_OR_RETURN(nlohmann::json out, compute_cases());
    if (before) {
      FRO_ASSIGN_OR_RETURN(const HostProbe after, probe_host());
      const CpuIdentity& cpu = before->cpu;
      out["host"] = {{"cpu",
                      {{"vendor", cpu.vendor}, {"brand", cpu.brand}, {"family", cpu.family}, {"model", cpu.model},
                       {"stepping", cpu.stepping}, {"avx2", cpu.avx2}, {"fma", cpu.fma}, {"avx512f", cpu.avx512f}}},
                     {"openmp",
                      {{"threads", before->parallel_threads},
                       {"wait_policy", string_or_null(before->openmp.wait_policy)},
                       {"spin_count", string_or_null(before->openmp.spin_count)}}},
                     {"before", host_json(*before)},
                     {"after", host_json(after)}};
    }
    return out;
  }

  Result<nlohmann::json> compute_cases() {
    if (case_ != "offline" && case_ != "offline_exact" && case_ != "realtime" && case_ != "adaptive" && case_ != "numerics" &&
        case_ != "all")
      return InvalidArgument("--case: expected offline|offline_exact|realtime|adaptive|numerics|all, got '" + case_ + "'");
    if (realtime_start_ != "warm" && realtime_start_ != "blend" && realtime_start_ != "patched")
      return InvalidArgument("--realtime-start: expected warm|blend|patched, got '" + realtime_start_ + "'");
    if (seed_iterations_ < 0 || seed_iterations_ > 10000)
      return InvalidArgument("--seed-iterations: must be in [0, 10000], got " + std::to_string(seed_iterations_));
    if (skip_unchanged_text_ != "on" && skip_unchanged_text_ != "off")
      return InvalidArgument("--skip-unchanged: expected on|off, got '" + skip_unchanged_text_ + "'");
    if (settle_frames_ < 1 || settle_frames_ > 64)
      return InvalidArgument("--settle-frames: must be in [1, 64], got " + std::to_string(settle_frames_));
    if (!(refresh_share_ >= 0 && refresh_share_ <= 1))
      return InvalidArgument("--refresh-share: must be in [0, 1], got " + std::to_string(refresh_share_));
    if (realtime_patch_margin_ < 0 || realtime_patch_margin_ > 64)
      return InvalidArgument("--realtime-patch-margin: must be in [0, 64] layer pixels, got " + std::to_string(realtime_patch_margin_));
    if (targets_ != "exact" && targets_ != "fast") return InvalidArgument("--targets: expected exact|fast, got '" + targets_ + "'");
    if (case_ == "adaptive") return adaptive_cases();
    if (case_ == "numerics") return numerics_case();
    if (frames_ < 2) return InvalidArgument("--frames: needs at least 2 (the first seeds the warm start), got " + std::to_string(frames_));
    if (baseline_frames_ < 1) return InvalidArgument("--baseline-frames: must be >= 1");
    if (eval_samples_ < 1 || eval_samples_ > 64) return InvalidArgument("--eval-pupil-samples: must be in [1, 64]");
    if (repeats_ < 1 || repeats_ > solver::baseline::kMaxRepeats)
      return InvalidArgument("--repeats: must be in [1, " + std::to_string(solver::baseline::kMaxRepeats) + "], got " +
                             std::to_string(repeats_));
    nlohmann::json cases = nlohmann::json::array();
    const bool all = case_ == "all";
    FRO_ASSIGN_OR_RETURN(const solver::baseline::QualityOptions q_options, quality());

    std::optional<OfflineReport> fast;
    if (all || case_ == "offline" || case_ == "offline_exact") {
      FRO_ASSIGN_OR_RETURN(solver::Scene scene, offline_scene());
      solver::baseline::OfflineCase oc{offline_spec(), options(solver::ModelKind::kFast, 100), scene, !no_baseline_, !no_quality_, q_options,
                                       repeats_};
      if (all || case_ == "offline") {
        FRO_ASSIGN_OR_RETURN(OfflineReport r, solver::baseline::run_offline(oc));
        cases.push_back(offline_json("offline", r, 1.5, 1024));
        fast = std::move(r);
      }
      if (all || case_ == "offline_exact") {
        oc.options.model = solver::ModelKind::kExact;
        oc.run_baseline = !no_baseline_ && !fast;  // run once per geometry: the baseline does not depend on our model
        FRO_ASSIGN_OR_RETURN(OfflineReport r, solver::baseline::run_offline(oc));
        if (fast && fast->baseline_ran) {
          r.baseline = std::move(fast->baseline);
          r.baseline_ran = true;
          r.baseline_retina = fast->baseline_retina;
          r.baseline_note = fast->baseline_note;
        }
        cases.push_back(offline_json("offline_exact", r, 15.0, 8192));
      }
    }
    if (all || case_ == "realtime") {
      solver::ProblemSpec spec = offline_spec();
      spec.retina = {700, 350, 38.0, 19.0};
      FRO_ASSIGN_OR_RETURN(auto frames, solver::baseline::moving_object_sequence(geometry(), 1.0, 0.4, 0.10, 0.5, frames_));
      solver::SolveOptions ro = options(solver::ModelKind::kFast, 5);
      ro.skip_unchanged = skip_unchanged_text_ == "on";
      ro.refresh_share = refresh_share_;
      ro.settle_frames = settle_frames_;
      solver::baseline::RealtimeCase rc{spec, ro, std::move(frames), !no_baseline_,
                                        baseline_frames_, !no_quality_, q_options, realtime_start_ != "blend",
                                        realtime_start_ == "patched", realtime_patch_margin_, seed_iterations_, repeats_};
      FRO_ASSIGN_OR_RETURN(RealtimeReport r, solver::baseline::run_realtime(rc));
      const bool q = !no_quality_;
      nlohmann::json j = {{"name", "realtime"},
                          {"start", realtime_start_},
                          {"seed_iterations", seed_iterations_},
                          {"solves_per_s", r.solves_per_s},
                          {"iteration_solves_per_s", r.iteration_solves_per_s},
                          {"frames_timed", r.frames_timed},
                          {"peak_rss_mb", mb(r.ours.peak_rss_bytes)},
                          {"goal_solves_per_s", 30.0},
                          {"goal_met", r.solves_per_s >= 30.0},
                          {"repeats", r.ours_runs_solves_per_s.size()},
                          {"solves_per_s_runs", r.ours_runs_solves_per_s},
                          {"goal_met_runs", std::count_if(r.ours_runs_solves_per_s.begin(), r.ours_runs_solves_per_s.end(),
                                                          [](double sps) { return sps >= 30.0; })},
                          {"runs_identical", r.ours_runs_identical},
                          {"ours", side_json(r.ours, q)}};
      if (q) j["worst_gaze_fpsnr_db"] = r.ours.quality.worst_gaze_fpsnr_db;
      if (ro.skip_unchanged) {
        j["skip_unchanged"] = {{"block_frames", r.blocks.frames},
                               {"refresh_share", refresh_share_},
                               {"settle_frames", settle_frames_},
                               {"mean_block_row_fraction", r.blocks.mean_row_fraction},
                               {"mean_block_col_fraction", r.blocks.mean_col_fraction}};
        if (!r.block_refused.empty()) j["skip_unchanged"]["first_refusal"] = r.block_refused;
      }
      if (realtime_start_ == "patched") {
        j["patch_margin_px"] = realtime_patch_margin_;
        j["mean_patched_fraction"] = r.mean_patched_fraction;
      }
      if (r.streaming_targets.measured) {
        const auto& st = r.streaming_targets;
        j["targets_full_s"] = st.full_s;
        j["targets_incremental_s"] = st.incremental_s;
        j["streaming_targets"] = {{"frames", st.frames},
                                  {"full_s", st.full_s},
                                  {"incremental_s", st.incremental_s},
                                  {"ratio", st.incremental_s > 0 ? st.full_s / st.incremental_s : 0.0},
                                  {"tile_fraction", st.tile_fraction},
                                  {"row_fraction", st.row_fraction},
                                  {"identical", st.identical},
                                  {"projected_solves_per_s", st.projected_solves_per_s}};
      }
      if (r.baseline_ran) {
        j["baseline_solves_per_s"] = r.baseline_solves_per_s;
        j["baseline_iteration_solves_per_s"] = r.baseline_iteration_solves_per_s;
        j["baseline_frames_timed"] = r.baseline_frames_timed;
        j["speedup"] = r.solves_per_s / r.baseline_solves_per_s;
        j["baseline_peak_rss_mb"] = mb(r.baseline.peak_rss_bytes);
        if (q) {
          j["baseline_worst_gaze_fpsnr_db"] = r.baseline.quality.worst_gaze_fpsnr_db;
          // The same frame as the baseline's (ours' worst_gaze_fpsnr_db is on ours' last frame).
          j["ours_worst_gaze_fpsnr_db_at_baseline_frame"] = r.ours_quality_at_baseline_frame.worst_gaze_fpsnr_db;
          j["ours_worst_gaze_fpsnr_central_db_at_baseline_frame"] = r.ours_quality_at_baseline_frame.worst_gaze_fpsnr_central_db;
        }
        j["baseline"] = side_json(r.baseline, q);
      }
      cases.push_back(j);
    }
    return nlohmann::json{{"class", "BENCH"}, {"scene", scene_},           {"grey", grey_}, {"targets", targets_},
                          {"threads", threads_}, {"prior_weight", prior_weight_}, {"eval_retina", eval_retina_}, {"cases", cases}};
  }

  Result<nlohmann::json> adaptive_cases() const {
    if (adaptive_size_ != "quarter" && adaptive_size_ != "half" && adaptive_size_ != "full")
      return InvalidArgument("--adaptive-size: expected quarter|half|full");
    if (iterations_ < 1) return InvalidArgument("--iterations: must be >= 1");
    FRO_ASSIGN_OR_RETURN(solver::ModelKind model, solver::parse_model_kind(model_));
    solver::ProblemSpec spec = offline_spec();
    solver::baseline::SceneGeometry g = geometry();
    FRO_ASSIGN_OR_RETURN(const solver::baseline::QualityOptions q_options, quality());
    if (adaptive_size_ != "full") {
      const int div = adaptive_size_ == "half" ? 2 : 4;
      spec.stack = optics::LayerStack::with_depths({1.0, 0.4}, {700 / div, (350 + div - 1) / div, 38.0, 19.0});
      spec.retina = {1200 / div, 600 / div, 38.0, 19.0};
      g.width = 700 / div;
      g.height = (350 + div - 1) / div;
    }
    solver::baseline::QualityOptions q_eval = q_options;
    q_eval.retina = spec.retina;  // quality on the study's own retina
    const solver::SolveOptions o = options(model, iterations_);
    std::vector<std::pair<std::string, std::vector<solver::Scene>>> scenes;
    scenes.push_back({"single_plane", {solver::baseline::single_plane(g, 0.7)}});
    FRO_ASSIGN_OR_RETURN(solver::Scene object, solver::baseline::object_on_black(g, 0.7, 0.10));
    scenes.push_back({"object_10pct_on_black", {object}});
    FRO_ASSIGN_OR_RETURN(solver::Scene rgbd, solver::baseline::full_field_rgbd(g, 0.4, 1.0));
    scenes.push_back({"full_field_rgbd", {rgbd}});
    FRO_ASSIGN_OR_RETURN(auto seq, solver::baseline::small_change_sequence(g, 0.7, 0.02, 4));
    scenes.push_back({"small_change_sequence", seq});
    FRO_ASSIGN_OR_RETURN(const std::vector<std::string> wanted, cli::parse_names(adaptive_scenes_, "--adaptive-scenes"));
    for (const std::string& w : wanted)
      if (std::none_of(scenes.begin(), scenes.end(), [&](const auto& s) { return s.first == w; }))
        return InvalidArgument("--adaptive-scenes: unknown scene '" + w + "'");
    FRO_ASSIGN_OR_RETURN(const std::vector<std::string> choices, cli::parse_names(adaptive_choices_, "--adaptive-choices"));
    solver::AdaptiveOptions ao;
    ao.select_focal_depths = ao.select_pupil_samples = ao.skip_empty_views = ao.skip_empty_tiles = false;
    for (const std::string& c : choices) {
      if (c == "auto") ao = solver::auto_adaptive_options();  // fro solve's default
      else if (c == "focal") ao.select_focal_depths = true;
      else if (c == "samples") ao.select_pupil_samples = true;
      else if (c == "views") ao.skip_empty_views = true;
      else if (c == "tiles") ao.skip_empty_tiles = true;
      else return InvalidArgument("--adaptive-choices: expected auto, focal, samples, views or tiles, got '" + c + "'");
    }
    if (adaptive_min_samples_ < 0) return InvalidArgument("--adaptive-min-samples: must be >= 0");
    if (adaptive_samples_per_blur_ < 0) return InvalidArgument("--adaptive-samples-per-blur: must be >= 0");
    if (adaptive_min_samples_ > 0) ao.min_pupil_samples = adaptive_min_samples_;
    if (adaptive_samples_per_blur_ > 0) ao.samples_per_blur_px = adaptive_samples_per_blur_;
    FRO_RETURN_IF_ERROR(solver::validate(ao));
    nlohmann::json cases = nlohmann::json::array();
    for (const auto& [scene_name, frames] : scenes) {
      if (!wanted.empty() && std::find(wanted.begin(), wanted.end(), scene_name) == wanted.end()) continue;
      FRO_ASSIGN_OR_RETURN(solver::baseline::AdaptiveStudy st,
                           solver::baseline::run_adaptive_study(scene_name, frames, spec, o, ao, q_eval, 2e-3));
      const double loss = st.full_quality.worst_gaze_fpsnr_db - st.adaptive_quality.worst_gaze_fpsnr_db;
      cases.push_back({{"name", "adaptive:" + scene_name},
                       {"frames", st.frames},
                       {"full_time_s", st.full_s},
                       {"adaptive_time_s", st.adaptive_s},
                       {"speedup", st.full_s / st.adaptive_s},
                       {"full_worst_gaze_fpsnr_db", st.full_quality.worst_gaze_fpsnr_db},
                       {"adaptive_worst_gaze_fpsnr_db", st.adaptive_quality.worst_gaze_fpsnr_db},
                       {"fpsnr_loss_db", loss},
                       {"default_eligible", loss <= 0.1},
                       {"full_iterations", st.full_iterations},
                       {"adaptive_iterations", st.adaptive_iterations},
                       {"reused_frames", st.reused_frames},
                       {"mean_changed_fraction", st.mean_changed_fraction},
                       {"block_frames", st.blocks.frames},
                       {"mean_block_row_fraction", st.blocks.mean_row_fraction},
                       {"mean_block_col_fraction", st.blocks.mean_col_fraction},
                       {"plan", st.plan.to_json()}});
    }
    return nlohmann::json{{"class", "BENCH"}, {"case", "adaptive"}, {"size", adaptive_size_}, {"model", model_},
                          {"iterations", iterations_}, {"choices", choices}, {"cases", cases}};
  }

  // Float against double over --iterations SART iterations (default 1000 here), on the assembled
  // baseline (which has both) and on our float solver against the baseline's double; and our result
  // twice with the same thread count. At 1/4 of the offline size (layers 175x88, retina 300x150).
  Result<nlohmann::json> numerics_case() const {
    namespace bl = solver::baseline;
    const int iterations = iterations_ == 30 ? 1000 : iterations_;
    solver::ProblemSpec spec = offline_spec();
    spec.stack = optics::LayerStack::with_depths({1.0, 0.4}, {175, 88, 38.0, 19.0});
    spec.retina = {300, 150, 38.0, 19.0};
    bl::SceneGeometry g{175, 88, {38.0, 19.0}, true, 1};
    FRO_ASSIGN_OR_RETURN(solver::Scene scene, bl::full_field_rgbd(g, 0.4, 1.0, 8));
    const bl::BaselineSpec bspec = bl::baseline_spec_for(spec, spec.focal_depths_d);
    FRO_ASSIGN_OR_RETURN(auto pf, bl::assemble_projection<float>(bspec));
    FRO_ASSIGN_OR_RETURN(auto pd, bl::assemble_projection<double>(bspec));
    const std::vector<float> targets = bl::render_baseline_targets(scene, spec, bspec, pf, 1);
    FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> start, solver::linear_blend(scene, spec.stack));
    FRO_ASSIGN_OR_RETURN(Eigen::VectorXf lf, bl::pack_layers<float>(bspec, start, 0));
    Eigen::VectorXd ld = lf.cast<double>();
    const Eigen::VectorXf bf = Eigen::Map<const Eigen::VectorXf>(targets.data(), pf.matrix.rows());
    const Eigen::VectorXd bd = bf.cast<double>();
    bl::SartOptions so;
    so.iterations = iterations;
    so.relaxation = 1.0;
    FRO_ASSIGN_OR_RETURN(auto sf, bl::sart_solve<float>(pf, bf, so, &lf));
    FRO_ASSIGN_OR_RETURN(auto sd, bl::sart_solve<double>(pd, bd, so, &ld));
    const Eigen::VectorXd diff = lf.cast<double>() - ld;
    // Ours (float, exact model, SART, same start and targets' rays) against the baseline's double.
    solver::SolveOptions o = options(solver::ModelKind::kExact, iterations);
    o.start = solver::StartKind::kBlend;
    FRO_ASSIGN_OR_RETURN(auto first, solver::solve(scene, spec, o));
    FRO_ASSIGN_OR_RETURN(auto second, solver::solve(scene, spec, o));
    FRO_ASSIGN_OR_RETURN(Eigen::VectorXf ours, bl::pack_layers<float>(bspec, first.layers, 0));
    FRO_ASSIGN_OR_RETURN(Eigen::VectorXf again, bl::pack_layers<float>(bspec, second.layers, 0));
    const Eigen::VectorXd ours_diff = ours.cast<double>() - ld;
    const auto rms = [](const Eigen::VectorXd& v) { return std::sqrt(v.squaredNorm() / static_cast<double>(v.size())); };
    nlohmann::json j = {{"name", "numerics"},
                        {"iterations", iterations},
                        {"size", "layers 175x88 at 1.0/0.4 D, retina 300x150, 5 focal x 7 gazes, 11x11, step, grey RGB-D scene"},
                        {"baseline_float_vs_double_max_abs", diff.cwiseAbs().maxCoeff()},
                        {"baseline_float_vs_double_rms", rms(diff)},
                        {"baseline_float_residual_last", sf.residual_rms.back()},
                        {"baseline_double_residual_last", sd.residual_rms.back()},
                        {"ours_float_vs_baseline_double_max_abs", ours_diff.cwiseAbs().maxCoeff()},
                        {"ours_float_vs_baseline_double_rms", rms(ours_diff)},
                        {"ours_residual_last", first.summary.residual_history.back()},
                        {"threads", threads_},
                        {"ours_identical_run_to_run", ours == again},
                        {"ours_run_to_run_max_abs", (ours - again).cwiseAbs().maxCoeff()}};
    for (int it : {10, 100, 1000})
      if (it <= iterations) j["residual_float_vs_double_at_" + std::to_string(it)] = {sf.residual_rms[static_cast<size_t>(it)], sd.residual_rms[static_cast<size_t>(it)]};
    return nlohmann::json{{"class", "BENCH"}, {"case", "numerics"}, {"cases", nlohmann::json::array({j})}};
  }

  static std::string human(const nlohmann::json& j) {
    std::ostringstream os;
    char line[320];
    if (j.contains("case") && j["case"] == "numerics") return j["cases"][0].dump(2);
    if (j.contains("case") && j["case"] == "adaptive") {
      for (const auto& c : j["cases"]) {
        std::snprintf(line, sizeof line, "%-32s full %7.2f s %6.2f dB   adaptive %7.2f s %6.2f dB   speedup %5.2fx  loss %+.2f dB\n",
                      c["name"].get<std::string>().c_str(), c["full_time_s"].get<double>(), c["full_worst_gaze_fpsnr_db"].get<double>(),
                      c["adaptive_time_s"].get<double>(), c["adaptive_worst_gaze_fpsnr_db"].get<double>(), c["speedup"].get<double>(),
                      c["fpsnr_loss_db"].get<double>());
        os << line;
      }
      return os.str();
    }
    for (const auto& c : j["cases"]) {
      const std::string n = c["name"];
      if (c.contains("time_s")) {
        std::snprintf(line, sizeof line, "%-14s ours %8.3f s  %7.1f MB", n.c_str(), c["time_s"].get<double>(), c["peak_rss_mb"].get<double>());
        os << line;
        if (c.contains("baseline_time_s")) {
          std::snprintf(line, sizeof line, "   baseline %8.3f s  %7.1f MB   speedup %6.1fx", c["baseline_time_s"].get<double>(),
                        c["baseline_peak_rss_mb"].get<double>(), c["speedup"].get<double>());
          os << line;
        }
      } else {
        std::snprintf(line, sizeof line, "%-14s ours %8.2f solves/s  %7.1f MB", n.c_str(), c["solves_per_s"].get<double>(),
                      c["peak_rss_mb"].get<double>());
        os << line;
        if (c.contains("baseline_solves_per_s")) {
          std::snprintf(line, sizeof line, "   baseline %8.2f solves/s   speedup %6.1fx", c["baseline_solves_per_s"].get<double>(),
                        c["speedup"].get<double>());
          os << line;
        }
        if (c.contains("streaming_targets")) {
          const auto& st = c["streaming_targets"];
          std::snprintf(line, sizeof line, "   targets full %.4f s, changed tiles only %.4f s (%.1f %% of tiles%s)",
                        st["full_s"].get<double>(), st["incremental_s"].get<double>(), 100.0 * st["tile_fraction"].get<double>(),
                        st["identical"].get<bool>() ? ", identical" : ", DIFFERENT");
          os << line;
        }
      }
      if (c.contains("worst_gaze_fpsnr_db")) {
        std::snprintf(line, sizeof line, "   worst-gaze F_PSNR %.2f dB", c["worst_gaze_fpsnr_db"].get<double>());
        os << line;
        if (c.contains("baseline_worst_gaze_fpsnr_db")) {
          std::snprintf(line, sizeof line, " (baseline %.2f dB)", c["baseline_worst_gaze_fpsnr_db"].get<double>());
          os << line;
        }
      }
      os << (c["goal_met"].get<bool>() ? "   goal met" : "   goal NOT met");
      if (c.contains("repeats") && c["repeats"].get<int>() > 1) {
        std::snprintf(line, sizeof line, " (middle of %d runs; met in %d%s)", c["repeats"].get<int>(), c["goal_met_runs"].get<int>(),
                      c["runs_identical"].get<bool>() ? "" : "; the runs' layers DIFFER");
        os << line;
      }
      os << "\n";
    }
    if (j.contains("host")) {
      const auto& b = j["host"]["before"];
      const auto& a = j["host"]["after"];
      std::snprintf(line, sizeof line,
                    "host           multiply-adds %.1f GFLOP/s on 1 thread (%.1f on %d), reads %.1f GB/s, dependent loads %.1f ns; "
                    "after: %.1f (%.1f), %.1f GB/s, %.1f ns\n",
                    b["fma_gflops_one_thread"].get<double>(), b["fma_gflops_all_threads"].get<double>(), b["threads"].get<int>(),
                    b["read_gbps_one_thread"].get<double>(), b["chase_ns"].get<double>(), a["fma_gflops_one_thread"].get<double>(),
                    a["fma_gflops_all_threads"].get<double>(), a["read_gbps_one_thread"].get<double>(), a["chase_ns"].get<double>());
      os << line;
      const auto& cpu = j["host"]["cpu"];
      std::snprintf(line, sizeof line, "cpu            %s family %d model %d stepping %d (%s)%s%s\n", cpu["vendor"].get<std::string>().c_str(),
                    cpu["family"].get<int>(), cpu["model"].get<int>(), cpu["stepping"].get<int>(), cpu["brand"].get<std::string>().c_str(),
                    cpu["avx2"].get<bool>() ? ", AVX2" : "", cpu["avx512f"].get<bool>() ? ", AVX-512F" : "");
      os << line;
      const auto& omp = j["host"]["openmp"];
      auto setting = [](const nlohmann::json& v) { return v.is_null() ? std::string("unset") : v.get<std::string>(); };
      std::snprintf(line, sizeof line, "openmp         %d threads, OMP_WAIT_POLICY %s, GOMP_SPINCOUNT %s: a parallel region %.1f us (after: %.1f)\n",
                    omp["threads"].get<int>(), setting(omp["wait_policy"]).c_str(), setting(omp["spin_count"]).c_str(),
                    b["parallel_region_us"].get<double>(), a["parallel_region_us"].get<double>());
      os << line;
    }
    return os.str();
  }

  int adaptive_min_samples_ = 0;
  double adaptive_samples_per_blur_ = 0;
  double prior_weight_ = 0;
  std::string realtime_start_ = "warm";
  int realtime_patch_margin_ = 2;
  double refresh_share_ = 0.0625;
  std::string skip_unchanged_text_ = "on";
  int settle_frames_ = 8;
  int seed_iterations_ = 0;
  int repeats_ = 1;
  std::string adaptive_scenes_, adaptive_choices_ = "focal,samples,views,tiles", targets_ = "exact";
  std::string case_ = "all", scene_ = "rgbd", out_, adaptive_size_ = "half", model_ = "exact", eval_retina_ = "600x300";
  int frames_ = 31, baseline_frames_ = 3, threads_ = 0, eval_samples_ = 11, iterations_ = 30;
  bool no_baseline_ = false, no_quality_ = false, grey_ = false, no_host_probe_ = false;
};

}  // namespace
FRO_REGISTER_COMMAND("fro", BenchCommand);
}  // namespace fro
