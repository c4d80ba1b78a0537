#include "solver/baseline/harness.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <limits>

#include "core/process_stats.h"
#include "solver/contrast.h"
#include "solver/fast_target_renderer.h"
#include "solver/forward_model.h"
#include "solver/metrics.h"
#include "solver/targets.h"

namespace fro::solver::baseline {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

WeightModel weight_model_of(WeightKind k) {
  switch (k) {
    case WeightKind::kUniform: return WeightModel::kUniform;
    case WeightKind::kStep: return WeightModel::kStep;
    case WeightKind::kAcuity: return WeightModel::kAcuity;
  }
  return WeightModel::kStep;
}

bool same_bits(const std::vector<cv::Mat>& a, const std::vector<cv::Mat>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].size() != b[i].size() || a[i].type() != b[i].type()) return false;
    for (int r = 0; r < a[i].rows; ++r)
      if (std::memcmp(a[i].ptr(r), b[i].ptr(r), static_cast<size_t>(a[i].cols) * a[i].elemSize()) != 0) return false;
  }
  return true;
}

Status check_repeats(int repeats) {
  if (repeats < 1 || repeats > kMaxRepeats)
    return InvalidArgument("repeats: must be in [1, " + std::to_string(kMaxRepeats) + "], got " + std::to_string(repeats));
  return Status::Ok();
}

// The start both sides share: linear blending unless the options ask for a flat start.
Result<std::vector<cv::Mat>> start_layers(const Scene& scene, const ProblemSpec& spec, const SolveOptions& o) {
  if (o.start == StartKind::kZero || o.start == StartKind::kHalf) {
    std::vector<cv::Mat> out;
    for (const auto& l : spec.stack.layers)
      out.emplace_back(l.sampling.height, l.sampling.width, CV_MAKETYPE(CV_32F, scene.channels()),
                       cv::Scalar::all(o.start == StartKind::kHalf ? 0.5 : 0.0));
    return out;
  }
  if (o.start == StartKind::kWarm) return o.warm_start;
  return linear_blend(scene, spec.stack);
}

// Plain SART per channel from `start`; returns the layers. `iterations_s` accumulates SART time.
Result<std::vector<cv::Mat>> baseline_solve(const AssembledProjection<float>& p, const BaselineSpec& bspec,
                                            const std::vector<float>& targets, int channels, const std::vector<cv::Mat>& start,
                                            const SolveOptions& o, double* iterations_s, std::vector<double>* history) {
  const std::int64_t rows = static_cast<std::int64_t>(p.rows.size());
  std::vector<std::vector<cv::Mat>> per_channel;  // [channel][layer]
  for (int c = 0; c < channels; ++c) {
    const int src_channel = start.front().channels() == 3 ? c : 0;
    FRO_ASSIGN_OR_RETURN(Eigen::VectorXf l, pack_layers<float>(bspec, start, src_channel));
    const Eigen::Map<const Eigen::VectorXf> b(targets.data() + static_cast<std::ptrdiff_t>(c * rows), rows);
    SartOptions so;
    so.iterations = o.iterations;
    so.relaxation = o.relaxation;
    so.record_residuals = c == 0 && history != nullptr;
    FRO_ASSIGN_OR_RETURN(SartSummary<float> s, sart_solve<float>(p, b, so, &l));
    *iterations_s += s.seconds;
    if (so.record_residuals) *history = s.residual_rms;
    per_channel.push_back(unpack_layers(bspec, l));
  }
  std::vector<cv::Mat> layers;
  for (size_t j = 0; j < bspec.stack.layers.size(); ++j) {
    if (channels == 1) {
      layers.push_back(per_channel[0][j]);
      continue;
    }
    cv::Mat merged;
    cv::merge(std::vector<cv::Mat>{per_channel[0][j], per_channel[1][j], per_channel[2][j]}, merged);
    layers.push_back(merged);
  }
  return layers;
}

// Assembles the baseline for `spec`, shrinking the retina by halves while the matrix would not fit
// its memory cap (and saying so in `note`).
Result<AssembledProjection<float>> assemble_fitting(BaselineSpec* bspec, std::string* note) {
  for (int attempt = 0; attempt < 6; ++attempt) {
    FRO_ASSIGN_OR_RETURN(SizeEstimate e, estimate_size(*bspec));
    if (static_cast<double>(e.matrix_bytes) <= static_cast<double>(bspec->max_matrix_bytes)) return assemble_projection<float>(*bspec);
    const optics::ImageSampling before = bspec->retina;
    bspec->retina.width = std::max(1, before.width / 2);
    bspec->retina.height = std::max(1, before.height / 2);
    *note += "the full matrix (" + std::to_string(e.entries) + " entries, " + std::to_string(e.matrix_bytes >> 20) +
             " MiB) exceeds the baseline's cap of " + std::to_string(bspec->max_matrix_bytes >> 20) + " MiB: retina " +
             std::to_string(before.width) + "x" + std::to_string(before.height) + " -> " + std::to_string(bspec->retina.width) +
             "x" + std::to_string(bspec->retina.height) + "; ";
  }
  return ResourceExhausted("baseline: the matrix does not fit even at a 32x smaller retina");
}

}  // namespace

Result<StreamingTargetsReport> measure_streaming_targets(const std::vector<Scene>& frames, const detail::FastTargetGeometry& geometry,
                                                         int channels) {
  if (frames.size() < 2) return InvalidArgument("streaming targets: need at least 2 frames, got " + std::to_string(frames.size()));
  StreamingTargetsReport rep;
  FRO_ASSIGN_OR_RETURN(auto renderer, detail::FastTargetRenderer::create(geometry));
  FRO_RETURN_IF_ERROR(renderer->render(frames.front(), channels).status());  // the first frame: in full, not timed
  std::vector<float> full;
  for (size_t f = 1; f < frames.size(); ++f) {
    // Alternate which goes first, so that neither always finds the caches warm.
    auto time_full = [&]() -> Status {
      const auto t0 = Clock::now();
      FRO_RETURN_IF_ERROR(detail::render_scene_targets_fast(frames[f], geometry.default_fov_deg, geometry.views, geometry.retina,
                                                            geometry.pixels, channels, full));
      rep.full_s += seconds_since(t0);
      return Status::Ok();
    };
    if (f % 2 == 1) FRO_RETURN_IF_ERROR(time_full());
    FRO_ASSIGN_OR_RETURN(detail::FastTargetReport r, renderer->render(frames[f], channels));
    if (f % 2 == 0) FRO_RETURN_IF_ERROR(time_full());
    rep.incremental_s += r.seconds;
    rep.tile_fraction += r.tile_fraction();
    rep.row_fraction += r.rows_total > 0 ? static_cast<double>(r.rows_rendered) / static_cast<double>(r.rows_total) : 0.0;
    rep.identical = rep.identical && full.size() == renderer->targets().size() &&
                    std::memcmp(full.data(), renderer->targets().data(), full.size() * sizeof(float)) == 0;
  }
  rep.frames = static_cast<int>(frames.size()) - 1;
  rep.full_s /= rep.frames;
  rep.incremental_s /= rep.frames;
  rep.tile_fraction /= rep.frames;
  rep.row_fraction /= rep.frames;
  rep.measured = true;
  return rep;
}

double process_cpu_seconds() {
  timespec ts{};
  if (clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts) != 0) return 0;
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

PeakRssProbe::PeakRssProbe() : reset_ok_(reset_peak_rss().ok()) {}
std::uint64_t PeakRssProbe::peak_bytes() const {
  if (!reset_ok_) return 0;
  auto p = peak_rss_bytes();
  return p.ok() ? *p : 0;
}

// The baseline's targets: every row's retinal pixel, rendered by the solver's target renderer (the
// same rays and scene compositing as ours), planar by channel: out[c * rows + r].
std::vector<float> render_baseline_targets(const Scene& scene, const ProblemSpec& spec, const BaselineSpec& bspec,
                                           const AssembledProjection<float>& p, int channels) {
  const std::int64_t rows = static_cast<std::int64_t>(p.rows.size());
  std::vector<float> out(static_cast<size_t>(rows) * channels);
  const detail::PreparedScene prepared = detail::prepare_scene(scene, detail::rig_fov(spec.stack), channels);
  std::int64_t r0 = 0;
  while (r0 < rows) {
    const int view = p.rows[static_cast<size_t>(r0)].view;
    std::int64_t r1 = r0;
    std::vector<std::int32_t> pixels;
    while (r1 < rows && p.rows[static_cast<size_t>(r1)].view == view) pixels.push_back(p.rows[static_cast<size_t>(r1++)].pixel);
    const View v = eye_view(bspec.viewer, view_gaze(bspec, view), view_focus_d(bspec, view), bspec.pupil_samples_per_side);
    std::vector<float> planar(pixels.size() * static_cast<size_t>(channels));
    detail::render_scene_pixels(prepared, v, bspec.retina, pixels, planar.data());
    for (int c = 0; c < channels; ++c)
      std::copy(planar.begin() + static_cast<std::ptrdiff_t>(c * pixels.size()),
                planar.begin() + static_cast<std::ptrdiff_t>((c + 1) * pixels.size()), out.begin() + c * rows + r0);
    r0 = r1;
  }
  return out;
}

BaselineSpec baseline_spec_for(const ProblemSpec& spec, const std::vector<double>& focal_depths_d) {
  BaselineSpec b;
  b.stack = spec.stack;
  b.viewer = spec.eye;
  b.retina = spec.retina;
  b.focal_depths_d = focal_depths_d;
  b.gazes = spec.gazes;
  b.pupil_samples_per_side = spec.pupil_samples;
  b.interpolation = LayerInterpolation::kBilinear;
  b.weights = weight_model_of(spec.weights);
  b.fovea_radius_deg = spec.weight_params.fovea_half_angle_deg;
  b.acuity_omega0_deg = spec.weight_params.mar0_deg;
  b.acuity_slope = spec.weight_params.mar_slope;
  b.max_matrix_bytes = static_cast<std::int64_t>(std::min<std::uint64_t>(effective_memory_budget(spec) / 2, std::uint64_t{6} << 30));
  return b;
}

Result<Quality> measure_quality(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                const QualityOptions& options) {
  const auto t0 = Clock::now();
  ProblemSpec eval = spec;
  if (options.retina) eval.retina = *options.retina;
  FRO_ASSIGN_OR_RETURN(MetricsReport m, evaluate_layers(layers, scene, eval, options.pupil_samples));
  Quality q;
  q.worst_gaze_fpsnr_db = m.worst_gaze_fpsnr_db;
  q.mean_fpsnr_db = m.mean_fpsnr_db;
  q.worst_gaze_fpsnr_central_db = m.worst_gaze_fpsnr_central_db;
  if (!options.contrast_gazes.empty()) {
    ContrastOptions co;
    co.pupil_samples = options.pupil_samples;
    co.band_min_cpd = options.contrast_band_min_cpd;
    co.band_max_cpd = options.contrast_band_max_cpd;
    q.worst_contrast_peak_error_d = 0;
    for (const optics::Gaze& g : options.contrast_gazes) {
      FRO_ASSIGN_OR_RETURN(ContrastCurve cc, contrast_curve(layers, scene, eval, g, co));
      q.worst_contrast_peak_error_d = std::max(q.worst_contrast_peak_error_d, std::abs(cc.peak_d - cc.target_depth_d));
    }
  }
  q.seconds = seconds_since(t0);
  return q;
}

size_t middle_run(const std::vector<double>& times_s) {
  std::vector<size_t> order(times_s.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return times_s[a] < times_s[b]; });
  return order.empty() ? 0 : order[order.size() / 2];
}

Result<OfflineReport> run_offline(const OfflineCase& c) {
  FRO_RETURN_IF_ERROR(check_repeats(c.repeats));
  OfflineReport rep;
  ProblemSpec spec = c.spec;
  spec.focal_depths_d = resolve_focal_depths(c.spec, &c.scene);
  rep.focal_depths_d = spec.focal_depths_d;
  const int channels = c.scene.channels();

  std::vector<SideReport> runs;  // ours, each from a fresh Solver
  for (int k = 0; k < c.repeats; ++k) {
    SideReport run;
    PeakRssProbe rss;
    const double cpu0 = process_cpu_seconds();
    const auto t0 = Clock::now();
    FRO_ASSIGN_OR_RETURN(auto solver, Solver::create(spec, c.options));
    run.model_s = seconds_since(t0);
    FRO_ASSIGN_OR_RETURN(SolveResult r, solver->solve(c.scene));
    run.iterations_s = r.summary.solve_s;
    run.targets_s = std::max(0.0, r.summary.setup_s - run.model_s);
    run.rows = r.summary.rows;
    run.cols = r.summary.cols;
    run.residual_history = r.summary.residual_history;
    if (solver->model()) {
      run.model_name = solver->model()->name();
      run.model_bytes = solver->model()->memory_bytes();
    }
    run.layers = std::move(r.layers);
    solver.reset();
    run.peak_rss_bytes = rss.peak_bytes();
    run.cpu_s = process_cpu_seconds() - cpu0;
    rep.ours_runs_time_s.push_back(run.time_s());
    if (!runs.empty()) {  // only the first run's layers are kept: a hundred runs would hold a hundred copies
      rep.ours_runs_identical = rep.ours_runs_identical && same_bits(run.layers, runs.front().layers);
      run.layers.clear();
    }
    runs.push_back(std::move(run));
  }
  // Peak memory: the first run's, the only one that starts from the process's own state (later
  // runs start with what the allocator kept of earlier ones: 249 against 322 MB in the realtime case).
  const std::uint64_t first_peak_rss = runs.front().peak_rss_bytes;
  std::vector<cv::Mat> first_layers = std::move(runs.front().layers);
  rep.ours = std::move(runs[middle_run(rep.ours_runs_time_s)]);
  rep.ours.peak_rss_bytes = first_peak_rss;
  rep.ours.layers = std::move(first_layers);

  if (c.run_baseline) {
    PeakRssProbe rss;
    const double cpu0 = process_cpu_seconds();
    BaselineSpec bspec = baseline_spec_for(spec, spec.focal_depths_d);
    auto t0 = Clock::now();
    FRO_ASSIGN_OR_RETURN(AssembledProjection<float> p, assemble_fitting(&bspec, &rep.baseline_note));
    rep.baseline.model_s = seconds_since(t0);
    rep.baseline_retina = bspec.retina;
    rep.baseline.model_name = "assembled Eigen::SparseMatrix<float, RowMajor> + plain SART (1 thread)";
    rep.baseline.rows = p.matrix.rows();
    rep.baseline.cols = p.matrix.cols();
    rep.baseline.entries = p.matrix.nonZeros();
    rep.baseline.model_bytes = static_cast<std::uint64_t>(p.summary.matrix_bytes);
    t0 = Clock::now();
    const std::vector<float> targets = render_baseline_targets(c.scene, spec, bspec, p, channels);
    rep.baseline.targets_s = seconds_since(t0);
    FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> start, start_layers(c.scene, spec, c.options));
    double* iterations_s = &rep.baseline.iterations_s;
    std::vector<double>* history = &rep.baseline.residual_history;
    FRO_ASSIGN_OR_RETURN(rep.baseline.layers, baseline_solve(p, bspec, targets, channels, start, c.options, iterations_s, history));
    rep.baseline_ran = true;
    rep.baseline.peak_rss_bytes = rss.peak_bytes();
    rep.baseline.cpu_s = process_cpu_seconds() - cpu0;
  }

  if (c.measure) {
    FRO_ASSIGN_OR_RETURN(rep.ours.quality, measure_quality(rep.ours.layers, c.scene, spec, c.quality));
    if (rep.baseline_ran) {
      FRO_ASSIGN_OR_RETURN(rep.baseline.quality, measure_quality(rep.baseline.layers, c.scene, spec, c.quality));
    }
  }
  return rep;
}

Result<RealtimeReport> run_realtime(const RealtimeCase& c) {
  if (c.frames.size() < 2) return InvalidArgument("realtime: needs at least 2 frames (frame 0 only seeds the warm start)");
  FRO_RETURN_IF_ERROR(check_repeats(c.repeats));
  RealtimeReport rep;
  ProblemSpec spec = c.spec;
  spec.focal_depths_d = resolve_focal_depths(c.spec, &c.frames.front());
  const int channels = c.frames.front().channels();

  std::optional<detail::FastTargetGeometry> target_geometry;
  // The frame the baseline ends on (it solves fewer frames): ours' layers there are kept for a
  // quality comparison on the same picture.
  const int baseline_frame = std::min<int>(c.baseline_frames, static_cast<int>(c.frames.size()) - 1);
  // One run of ours over the stream: the model is built once; each frame renders its targets and
  // warm-starts. What the report takes from the run.
  struct OursRun {
    SideReport side;
    double solves_per_s = 0, iteration_solves_per_s = 0, solver_targets_total = 0, mean_patched_fraction = 0;
    BlockTally blocks;
    std::string block_refused;
    std::vector<cv::Mat> at_baseline_frame;
  };
  std::vector<OursRun> runs;
  for (int k = 0; k < c.repeats; ++k) {
    OursRun run;
    PeakRssProbe rss;
    double cpu_frames = 0;
    auto t0 = Clock::now();
    FRO_ASSIGN_OR_RETURN(auto solver, Solver::create(spec, c.options));
    run.side.model_s = seconds_since(t0);
    if (solver->model()) {
      run.side.model_name = solver->model()->name();
      run.side.model_bytes = solver->model()->memory_bytes();
    }
    std::vector<cv::Mat> seed;
    if (c.seed_iterations > 0) {
      SolveOptions so = c.options;
      so.iterations = c.seed_iterations;
      so.skip_unchanged = false;
      FRO_ASSIGN_OR_RETURN(SolveResult s, ::fro::solver::solve(c.frames.front(), spec, so));
      seed = std::move(s.layers);
    }
    FRO_ASSIGN_OR_RETURN(SolveResult prev, solver->solve(c.frames.front(), seed.empty() ? nullptr : &seed));
    std::vector<cv::Mat> blend_before;  // patch_changes: the previous frame's blend
    if (c.warm_start && c.patch_changes) {
      FRO_ASSIGN_OR_RETURN(blend_before, linear_blend(c.frames.front(), spec.stack));
    }
    double frame_total = 0, iter_total = 0;
    for (size_t f = 1; f < c.frames.size(); ++f) {
      t0 = Clock::now();
      const double cpu0 = process_cpu_seconds();
      const std::vector<cv::Mat>* start = c.warm_start ? &prev.layers : nullptr;
      std::vector<cv::Mat> patched;
      if (c.warm_start && c.patch_changes) {
        FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> blend, update_linear_blend(c.frames[f - 1], blend_before, c.frames[f], spec.stack));
        double fraction = 0;
        FRO_ASSIGN_OR_RETURN(patched, patched_warm_start(prev.layers, blend_before, blend, c.patch_margin_px, &fraction));
        run.mean_patched_fraction += fraction / static_cast<double>(c.frames.size() - 1);
        blend_before = std::move(blend);
        start = &patched;
      }
      FRO_ASSIGN_OR_RETURN(SolveResult r, solver->solve(c.frames[f], start));
      frame_total += seconds_since(t0);
      cpu_frames += process_cpu_seconds() - cpu0;
      iter_total += r.summary.solve_s;
      run.solver_targets_total += r.summary.targets_s;
      run.blocks.add(r.summary);
      if (!r.summary.block_update && run.block_refused.empty()) run.block_refused = r.summary.block_refused;
      run.side.rows = r.summary.rows;
      run.side.cols = r.summary.cols;
      if (static_cast<int>(f) == baseline_frame) run.at_baseline_frame = r.layers;
      prev = std::move(r);
    }
    run.blocks.finish();
    const int frames_timed = static_cast<int>(c.frames.size()) - 1;
    run.side.iterations_s = iter_total / frames_timed;
    run.side.targets_s = (frame_total - iter_total) / frames_timed;
    run.solves_per_s = frames_timed / frame_total;
    run.iteration_solves_per_s = iter_total > 0 ? frames_timed / iter_total : 0;
    run.side.layers = std::move(prev.layers);
    run.side.cpu_s = cpu_frames / frames_timed;  // per frame
    if (c.options.targets == TargetKind::kFast && solver->model() && !target_geometry)
      target_geometry = detail::FastTargetGeometry{detail::rig_fov(spec.stack), solver->model()->setup().views, spec.retina,
                                                   solver->model()->kept_rows(0)};
    solver.reset();
    run.side.peak_rss_bytes = rss.peak_bytes();
    rep.ours_runs_solves_per_s.push_back(run.solves_per_s);
    if (!runs.empty()) {  // only the first run's layers are kept, as in run_offline
      rep.ours_runs_identical = rep.ours_runs_identical && same_bits(run.side.layers, runs.front().side.layers);
      run.side.layers.clear();
      run.at_baseline_frame.clear();
    }
    runs.push_back(std::move(run));
  }
  std::vector<double> frame_times_s;  // the middle run by time a frame
  for (double sps : rep.ours_runs_solves_per_s) frame_times_s.push_back(1.0 / sps);
  std::vector<cv::Mat> first_layers = std::move(runs.front().side.layers);
  std::vector<cv::Mat> ours_at_baseline_frame = std::move(runs.front().at_baseline_frame);
  OursRun& middle = runs[middle_run(frame_times_s)];
  rep.frames_timed = static_cast<int>(c.frames.size()) - 1;
  rep.ours = std::move(middle.side);
  rep.ours.peak_rss_bytes = runs.front().side.peak_rss_bytes;  // the first run's, as in run_offline
  rep.ours.layers = std::move(first_layers);
  rep.solves_per_s = middle.solves_per_s;
  rep.iteration_solves_per_s = middle.iteration_solves_per_s;
  rep.mean_patched_fraction = middle.mean_patched_fraction;
  rep.blocks = middle.blocks;
  rep.block_refused = middle.block_refused;
  const double solver_targets_total = middle.solver_targets_total;
  if (target_geometry) {
    FRO_ASSIGN_OR_RETURN(rep.streaming_targets, measure_streaming_targets(c.frames, *target_geometry, channels));
    const double frame_s = 1.0 / rep.solves_per_s;
    const double solver_targets_s = solver_targets_total / rep.frames_timed;
    rep.streaming_targets.projected_solves_per_s = 1.0 / (frame_s - solver_targets_s + rep.streaming_targets.incremental_s);
  }

  const int baseline_frames = std::min<int>(c.baseline_frames, static_cast<int>(c.frames.size()) - 1);
  if (c.run_baseline && baseline_frames > 0) {
    PeakRssProbe rss;
    BaselineSpec bspec = baseline_spec_for(spec, spec.focal_depths_d);
    auto t0 = Clock::now();
    std::string note;
    FRO_ASSIGN_OR_RETURN(AssembledProjection<float> p, assemble_fitting(&bspec, &note));
    rep.baseline.model_s = seconds_since(t0);
    rep.baseline.model_name = "assembled Eigen::SparseMatrix<float, RowMajor> + plain SART (1 thread)";
    rep.baseline.rows = p.matrix.rows();
    rep.baseline.cols = p.matrix.cols();
    rep.baseline.entries = p.matrix.nonZeros();
    rep.baseline.model_bytes = static_cast<std::uint64_t>(p.summary.matrix_bytes);
    double unused = 0;
    std::vector<float> targets = render_baseline_targets(c.frames.front(), spec, bspec, p, channels);
    FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> start, start_layers(c.frames.front(), spec, c.options));
    FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> prev, baseline_solve(p, bspec, targets, channels, start, c.options, &unused, nullptr));
    std::vector<cv::Mat> blend_before;
    if (c.warm_start && c.patch_changes) {
      FRO_ASSIGN_OR_RETURN(blend_before, linear_blend(c.frames.front(), spec.stack));
    }
    double frame_total = 0, iter_total = 0, cpu_frames = 0;
    for (int f = 1; f <= baseline_frames; ++f) {
      t0 = Clock::now();
      const double cpu0 = process_cpu_seconds();
      targets = render_baseline_targets(c.frames[static_cast<size_t>(f)], spec, bspec, p, channels);
      double iter = 0;
      if (!c.warm_start) {
        FRO_ASSIGN_OR_RETURN(prev, start_layers(c.frames[static_cast<size_t>(f)], spec, c.options));
      } else if (c.patch_changes) {
        FRO_ASSIGN_OR_RETURN(std::vector<cv::Mat> blend,
                             update_linear_blend(c.frames[static_cast<size_t>(f - 1)], blend_before, c.frames[static_cast<size_t>(f)], spec.stack));
        FRO_ASSIGN_OR_RETURN(prev, patched_warm_start(prev, blend_before, blend, c.patch_margin_px));
        blend_before = std::move(blend);
      }
      FRO_ASSIGN_OR_RETURN(prev, baseline_solve(p, bspec, targets, channels, prev, c.options, &iter, nullptr));
      frame_total += seconds_since(t0);
      cpu_frames += process_cpu_seconds() - cpu0;
      iter_total += iter;
    }
    rep.baseline.cpu_s = cpu_frames / baseline_frames;  // per frame
    rep.baseline_frames_timed = baseline_frames;
    rep.baseline.iterations_s = iter_total / baseline_frames;
    rep.baseline.targets_s = (frame_total - iter_total) / baseline_frames;
    rep.baseline_solves_per_s = baseline_frames / frame_total;
    rep.baseline_iteration_solves_per_s = iter_total > 0 ? baseline_frames / iter_total : 0;
    rep.baseline.layers = std::move(prev);
    rep.baseline_ran = true;
    rep.baseline.peak_rss_bytes = rss.peak_bytes();
  }

  if (c.measure) {
    FRO_ASSIGN_OR_RETURN(rep.ours.quality, measure_quality(rep.ours.layers, c.frames.back(), spec, c.quality));
    const Scene& baseline_last = c.frames[static_cast<size_t>(baseline_frames)];
    if (rep.baseline_ran) {
      FRO_ASSIGN_OR_RETURN(rep.baseline.quality, measure_quality(rep.baseline.layers, baseline_last, spec, c.quality));
      FRO_ASSIGN_OR_RETURN(rep.ours_quality_at_baseline_frame,
                           measure_quality(ours_at_baseline_frame, baseline_last, spec, c.quality));
    }
  }
  return rep;
}

void BlockTally::add(const SolveSummary& s) {
  if (!s.block_update) return;
  ++frames;
  mean_row_fraction += static_cast<double>(s.block_rows) / static_cast<double>(s.rows);
  mean_col_fraction += static_cast<double>(s.block_cols) / static_cast<double>(s.cols);
}
void BlockTally::finish() {
  if (frames > 0) mean_row_fraction /= frames, mean_col_fraction /= frames;
}

Result<AdaptiveStudy> run_adaptive_study(const std::string& name, const std::vector<Scene>& frames, const ProblemSpec& spec,
                                         const SolveOptions& options, const AdaptiveOptions& adaptive,
                                         const QualityOptions& quality, double warm_tolerance) {
  if (frames.empty()) return InvalidArgument("adaptive study: no frames");
  AdaptiveStudy st;
  st.scene_name = name;
  st.frames = static_cast<int>(frames.size());
  ProblemSpec full = spec;
  full.focal_depths_d = resolve_focal_depths(spec, &frames.front());

  // Full: one model, every frame solved, warm-started after the first.
  std::vector<cv::Mat> full_layers;
  {
    auto t0 = Clock::now();
    FRO_ASSIGN_OR_RETURN(auto solver, Solver::create(full, options));
    for (const Scene& s : frames) {
      FRO_ASSIGN_OR_RETURN(SolveResult r, solver->solve(s, full_layers.empty() ? nullptr : &full_layers));
      st.full_iterations += r.summary.iterations;
      full_layers = std::move(r.layers);
    }
    st.full_s = seconds_since(t0) / st.frames;
    st.full_iterations /= st.frames;
  }
  // Adaptive: planned on the first frame (a sequence keeps one geometry), then streamed (one frame: solved).
  std::vector<cv::Mat> adaptive_layers;
  {
    auto t0 = Clock::now();
    FRO_ASSIGN_OR_RETURN(st.plan, plan_adaptive(frames.front(), full, options, adaptive));
    SolveOptions o = st.plan.options;
    if (frames.size() > 1) o.tolerance = warm_tolerance;
    if (frames.size() == 1) {
      // One frame is solved as `fro solve --adaptive` solves it. Why not the stream: its
      // change-tracking renderer prepares every scene plane's tiles for frames that never come
      // (on the 32-slice RGB-D scene that made the adaptive side slower than the full one).
      FRO_ASSIGN_OR_RETURN(SolveResult r, solve(frames.front(), st.plan.spec, o));
      st.adaptive_iterations = r.summary.iterations;
      st.blocks.add(r.summary);
      adaptive_layers = std::move(r.layers);
    } else {
      FRO_ASSIGN_OR_RETURN(auto stream, AdaptiveStream::create(st.plan.spec, o));
      for (const Scene& s : frames) {
        FRO_ASSIGN_OR_RETURN(AdaptiveStream::Frame f, stream->next(s));
        st.reused_frames += f.reused ? 1 : 0;
        st.adaptive_iterations += f.reused ? 0 : f.summary.iterations;
        if (!f.reused) st.blocks.add(f.summary);
        if (&s != &frames.front()) st.mean_changed_fraction += f.changed_fraction;
        adaptive_layers = std::move(f.layers);
      }
    }
    st.adaptive_s = seconds_since(t0) / st.frames;
    st.adaptive_iterations /= st.frames;
    if (frames.size() > 1) st.mean_changed_fraction /= static_cast<double>(frames.size() - 1);
    st.blocks.finish();
  }
  FRO_ASSIGN_OR_RETURN(st.full_quality, measure_quality(full_layers, frames.back(), full, quality));
  FRO_ASSIGN_OR_RETURN(st.adaptive_quality, measure_quality(adaptive_layers, frames.back(), full, quality));
  return st;
}

}  // namespace fro::solver::baseline
