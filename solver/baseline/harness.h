// The benchmark harness behind `fro bench`, bench/solver_bench.cpp and the trade table
// (docs/PERFORMANCE.md): runs the solver and the assembled-matrix baseline on one problem side by
// side in one process, and measures time, peak resident memory and quality (worst-gaze F_PSNR with
// the exact model, and the contrast peak's error in diopters).
//
// What is timed, for both sides alike:
//   model_s      building the forward model (ours: Solver::create; baseline: estimate + assembly)
//   iterations_s the iterations only
//   time_s       model_s + iterations_s (the paper's 99 s are this: 100 SART iterations on an
//                assembled matrix, targets rendered beforehand)
// Target rendering is reported on its own (targets_s) and left out of time_s; in the realtime case
// it is part of every frame and counted there (solves_per_s), on both sides.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/baseline/assembled_projection.h"
#include "solver/adaptive.h"
#include "solver/baseline/sart.h"
#include "solver/fast_target_renderer.h"
#include "solver/problem.h"
#include "solver/scene.h"
#include "solver/solve.h"

namespace fro::solver::baseline {

// The baseline's problem for a solver problem: same layers, eye, retina, views, samples, weights.
BaselineSpec baseline_spec_for(const ProblemSpec& spec, const std::vector<double>& focal_depths_d);

// The baseline's right-hand side: every matrix row's retinal pixel rendered by the solver's target
// renderer (the same rays and compositing as ours), planar by channel: out[c * rows + r].
std::vector<float> render_baseline_targets(const Scene& scene, const ProblemSpec& spec, const BaselineSpec& bspec,
                                           const AssembledProjection<float>& p, int channels);

// How quality is measured: the exact model (rays, bilinear taps) at `pupil_samples` per side, over
// spec's gazes and focal depths; the contrast peak at `contrast_gazes` (empty: skipped).
struct QualityOptions {
  int pupil_samples = 11;
  // Evaluate on a coarser retina than the solve when set (the trade table's many rows); the
  // figures then say so. Unset: the solve's retina.
  std::optional<optics::ImageSampling> retina;
  std::vector<optics::Gaze> contrast_gazes;  // contrast curves need a scene whose nearest plane is the target
  double contrast_band_min_cpd = 2.0, contrast_band_max_cpd = 4.0;
};

struct Quality {
  double worst_gaze_fpsnr_db = 0, mean_fpsnr_db = 0;
  double worst_gaze_fpsnr_central_db = 0;
  double worst_contrast_peak_error_d = -1;  // -1: not measured
  double seconds = 0;
};
Result<Quality> measure_quality(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                const QualityOptions& options);

struct SideReport {
  double model_s = 0, iterations_s = 0, targets_s = 0;
  double time_s() const { return model_s + iterations_s; }
  // Process CPU seconds over the side's whole phase (targets included): on a loaded shared machine
  // wall times stretch, CPU time much less (cpu_s / threads is what an idle machine would take).
  double cpu_s = 0;
  std::uint64_t peak_rss_bytes = 0;  // peak resident memory of this side's phase (0: unknown)
  std::string model_name;
  std::int64_t rows = 0, cols = 0, entries = 0;  // entries: baseline matrix non-zeros
  std::uint64_t model_bytes = 0;
  std::vector<double> residual_history;
  Quality quality;
  std::vector<cv::Mat> layers;
};

// Repeated timings of ours (OfflineCase::repeats, RealtimeCase::repeats): each repeat runs ours
// afresh in the same process, and the report's figures are those of the middle run, by time: for
// an even count the slower of the two middle runs. Why: on a shared host one run can land in a
// slow minute; the middle of several says what the code does, and the list says how much the host
// moved it. The baseline runs once (it is slow, and only its ratio to ours is quoted).
inline constexpr int kMaxRepeats = 100;
// Index of the middle run of `times_s` (seconds, lower is better) as above; 0 for one run.
size_t middle_run(const std::vector<double>& times_s);

struct OfflineCase {
  ProblemSpec spec;
  SolveOptions options;
  Scene scene;
  bool run_baseline = true;
  bool measure = true;  // quality of both sides
  QualityOptions quality;
  int repeats = 1;  // ours' timed runs, in [1, kMaxRepeats]
};
struct OfflineReport {
  // ours: the middle run's figures; its peak_rss_bytes and layers are the first run's (run_offline
  // says why; ours_runs_identical says whether every run's layers equal them).
  SideReport ours, baseline;
  std::vector<double> ours_runs_time_s;  // every run's time_s, in run order
  bool ours_runs_identical = true;       // every run's layers, bit for bit, equal to the first's
  bool baseline_ran = false;
  // When the full baseline matrix would not fit, it runs on a smaller retina (and says so).
  optics::ImageSampling baseline_retina;
  std::string baseline_note;
  std::vector<double> focal_depths_d;
};
Result<OfflineReport> run_offline(const OfflineCase& c);

// A moving scene: frame 0 starts from linear blending (not timed), every later frame warm-starts
// from the previous frame's layers.
struct RealtimeCase {
  ProblemSpec spec;
  SolveOptions options;
  std::vector<Scene> frames;
  bool run_baseline = true;
  int baseline_frames = 3;  // the baseline is slow: time this many warm frames
  bool measure = true;       // quality of the last frame
  QualityOptions quality;
  // true: each frame starts from the previous frame's layers (the case). false: from the
  // frame's own linear blending (options.start), for both sides: what the warm start is worth.
  bool warm_start = true;
  // With warm_start: each frame starts from patched_warm_start (the previous layers, the frame's
  // blend where the blend changed, grown by patch_margin_px), for both sides; its cost is in the
  // frame's time.
  bool patch_changes = false;
  int patch_margin_px = 2;
  // Iterations of the seed frame (frame 0, not timed) before ours solves it as a stream's first
  // frame: 0 for none (frame 0 gets the frame's own iterations, from its blend). Why: a stream that
  // has run for a while has a converged background; a short run of frames from a 5-iteration seed
  // measures mostly how far the background got (docs/PERFORMANCE.md, session 8). Ours only.
  int seed_iterations = 0;
  int repeats = 1;  // ours' timed runs of the whole stream, in [1, kMaxRepeats]
};
// Fast targets only: the timed frames' targets rendered both ways side by side, on the solver's own
// geometry (views, kept rows): in full (detail::render_scene_targets_fast, what Solver::solve runs
// before session 4) and streamed (detail::FastTargetRenderer, only the changed tiles, what
// Solver::solve runs from its second solve on).
struct StreamingTargetsReport {
  bool measured = false;
  int frames = 0;
  double full_s = 0, incremental_s = 0;    // per frame (means)
  double tile_fraction = 0, row_fraction = 0;  // re-rendered, mean over the frames
  bool identical = true;                   // every streamed frame equal, bit for bit, to the full one
  // The frame rate with the streamed targets in place of the solver's: per frame, the solve's time
  // less its own target time plus the streamed render's (a projection until Solver streams them).
  double projected_solves_per_s = 0;
};
// The solves of a run that updated a block (skip_unchanged / skip_empty), and the block's mean
// share of the rows and of the layer pixels over them.
struct BlockTally {
  int frames = 0;
  double mean_row_fraction = 0, mean_col_fraction = 0;
  void add(const SolveSummary& s);  // a solve's block, if it took one
  void finish();                    // sums -> means
};
struct RealtimeReport {
  // targets_s and iterations_s are per frame (means). Ours: the middle run of the stream; its
  // peak_rss_bytes, layers and quality are the first run's, as in OfflineReport.
  SideReport ours, baseline;
  std::vector<double> ours_runs_solves_per_s;  // every run's solves_per_s, in run order
  bool ours_runs_identical = true;             // every run's last layers, bit for bit, equal to the first's
  StreamingTargetsReport streaming_targets;
  double solves_per_s = 0, baseline_solves_per_s = 0;                          // targets + iterations
  double iteration_solves_per_s = 0, baseline_iteration_solves_per_s = 0;      // iterations only
  int frames_timed = 0, baseline_frames_timed = 0;
  bool baseline_ran = false;
  // The baseline solves fewer frames than ours; `ours.quality` is on ours' last frame, this one on
  // the baseline's last frame, so that the two sides' quality compares the same picture.
  Quality ours_quality_at_baseline_frame;
  double mean_patched_fraction = 0;  // patch_changes: of the layer pixels, per timed frame of ours
  // options.skip_unchanged: ours' timed frames that updated a block, the block's mean share of the
  // rows and of the layer pixels over those frames, and the first frame's reason for not taking one.
  BlockTally blocks;
  std::string block_refused;
};
Result<RealtimeReport> run_realtime(const RealtimeCase& c);
// The side-by-side target measurement run_realtime makes (frames after the first are timed).
Result<StreamingTargetsReport> measure_streaming_targets(const std::vector<Scene>& frames, const detail::FastTargetGeometry& geometry,
                                                         int channels);

// --adaptive against the full model on one scene (or a sequence: frames after the first are
// warm-started; the adaptive side reuses unchanged frames and stops at `warm_tolerance`). Times are
// end to end (targets + model + iterations: adaptive saves on all three); quality is measured on
// the FULL problem's focal depths and gazes, for both sides, on the last frame.
struct AdaptiveStudy {
  std::string scene_name;
  double full_s = 0, adaptive_s = 0;  // per frame for sequences
  Quality full_quality, adaptive_quality;
  AdaptivePlan plan;
  int frames = 1, reused_frames = 0;
  double mean_changed_fraction = 0;
  double full_iterations = 0, adaptive_iterations = 0;  // per frame
  BlockTally blocks;  // the adaptive side's solved frames (skip_empty tiles)
};
Result<AdaptiveStudy> run_adaptive_study(const std::string& name, const std::vector<Scene>& frames, const ProblemSpec& spec,
                                         const SolveOptions& options, const AdaptiveOptions& adaptive,
                                         const QualityOptions& quality, double warm_tolerance);

// Peak RSS around a phase: resets the kernel's high-water mark (where it can) and reads it after.
double process_cpu_seconds();

class PeakRssProbe {
 public:
  PeakRssProbe();
  std::uint64_t peak_bytes() const;  // 0 when unknown

 private:
  bool reset_ok_ = false;
};

}  // namespace fro::solver::baseline
