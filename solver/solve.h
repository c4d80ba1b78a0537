// Layer decomposition: FRO (all gazes, weighted), RO (gaze 0 only), LFS (pinhole views across the
// eye-box, in metric units) and linear depth-weighted blending (closed form). Each colour channel is
// solved on its own; a grey scene once. Layers are additive (the design leaves room for attenuating
// layers: the log-domain solve would sit behind the same ForwardModel).
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/fast_target_renderer.h"
#include "solver/forward_model.h"
#include "solver/problem.h"
#include "solver/scene.h"

namespace fro::solver {

enum class Method { kFro, kRo, kLfs, kBlend };
std::string to_string(Method m);
Result<Method> parse_method(const std::string& text);

// sart: the paper's SART with relaxation and [0,1] bounds. fista: accelerated projected gradient
// (FISTA with adaptive restart), step 1/L with L from a few power iterations.
enum class SolverKind { kSart, kFista };
std::string to_string(SolverKind s);
Result<SolverKind> parse_solver_kind(const std::string& text);

// How the target retinal images are rendered. exact: traced pupil samples (optics.md "Targets");
// fast: each scene plane blurred per focus and warped per gaze (the fast model's structure), planes
// composited with their blurred alpha (detail::render_scene_targets_fast); approximate at
// occlusion edges, much cheaper for many-plane scenes (docs/PERFORMANCE.md).
enum class TargetKind { kExact, kFast };
std::string to_string(TargetKind t);
Result<TargetKind> parse_target_kind(const std::string& text);

// Where the iterations start. kAuto: linear blending for fro/ro/lfs (optics.md "measured caution":
// pixels that no fovea sees keep their start, so the start must be a sensible image); kWarm: the
// layers in SolveOptions::warm_start (a previous solution).
enum class StartKind { kAuto, kZero, kHalf, kBlend, kWarm };
std::string to_string(StartKind s);
Result<StartKind> parse_start_kind(const std::string& text);

struct SolveOptions {
  Method method = Method::kFro;
  ModelKind model = ModelKind::kExact;
  TargetKind targets = TargetKind::kExact;
  SolverKind solver = SolverKind::kSart;
  int iterations = 100;
  double relaxation = 1.0;  // SART's lambda, in (0, 2)
  // Stop early when the relative drop of the residual over one iteration is below this (0: never).
  double tolerance = 0.0;
  // Weight mu of a pull toward the start layers (Tikhonov): each layer pixel's update becomes
  // (P'^T M r + mu (l0 - l)) / (c + mu), c its weighted column sum. 0 (default) is the paper's SART.
  // Why: with step weights, the layer pixels seen only by the rim of the foveas are barely
  // constrained; plain SART drives them to 0 or 1 over the iterations, which shows as a bright
  // ring in every other gaze's periphery (docs/REPRODUCTION.md). A mu of about the column sum of a
  // rim pixel holds those at the start and leaves the well-seen pixels (c >> mu) as they were.
  double prior_weight = 0.0;
  StartKind start = StartKind::kAuto;
  std::vector<cv::Mat> warm_start;  // kWarm: one image per layer, CV_32FC1 or CV_32FC3, layer sizes
  // lfs: an n x n grid of pinholes spanning the eye-box (metres, full width).
  int lfs_views_per_side = 5;
  double eyebox_m = 0.010;
  // A stream's solve (Solver, fast targets, SART, warm-started) updates only the layer pixels that
  // the rows whose targets changed since the previous frame see, from the residual of the rows that
  // see those pixels: block-coordinate SART (ForwardModel::make_block). The rest of the layers keep
  // the start's values and none of their products are computed. Why: a moving object changes a
  // tenth of a realtime frame's rows, and the unchanged rest is already solved by the frames
  // before (docs/PERFORMANCE.md, "skipping unchanged tiles"). A solve that can't (the first frame,
  // a full render, FISTA, the exact model) updates everything and says why in
  // SolveSummary::block_refused.
  bool skip_unchanged = false;
  // skip_unchanged: each block frame also refreshes this share of every view's rows, the next in a
  // cycle over the rows, so that what does not change keeps converging over the frames (the
  // block-coordinate method's cyclic sweep; 0: never, and the unchanged rest stays as the frames
  // before left it).
  double refresh_share = 0.0625;
  // skip_unchanged: a row whose target changed stays in the blocks of this many frames (this one
  // and the next settle_frames - 1). Why: the region a moving object uncovers gets its target once,
  // and five iterations from a ghosted start leave it unfinished; a full solve would go on
  // improving it in the frames after (docs/PERFORMANCE.md, session 8). 1: only this frame's.
  int settle_frames = 8;
  // A SART solve with the fast model updates only the layer pixels that the lit rows see (a row is
  // lit when its target or the start's product P x0 is non-zero in some channel), from the residual
  // of the rows that see those pixels: the same block-coordinate SART as skip_unchanged. Lossless:
  // a layer pixel that only dark rows see is 0 at the start (a dark row's product is 0 and the
  // model and the layers are non-negative) and stays 0 in the full solve too (its gradient is never
  // positive and the step clamps at 0), so the layers are the full solve's. Why: an object on
  // black lights a small part of each view's fovea, and the full solve spends its products on the
  // dark rest (issue 4, "tiles whose targets are empty are skipped"). Taken when skip_unchanged
  // took no block; refused, with the reason in SolveSummary::block_refused, for the exact model,
  // FISTA, or a block of nearly every row (kMaxEmptyBlockRowShare in solve.cpp).
  bool skip_empty = false;
  int threads = 0;  // OpenMP threads; 0: the runtime's default
  // Polled once per iteration; returning true ends the solve with Termination::kCancelled.
  std::function<bool()> cancel;
};
Status validate(const SolveOptions& options);

enum class Termination { kIterationLimit, kConverged, kCancelled, kClosedForm };
std::string to_string(Termination t);

struct MemoryEstimate {
  std::uint64_t targets_bytes = 0;
  std::uint64_t model_bytes = 0;
  std::uint64_t work_bytes = 0;
  std::uint64_t total() const { return targets_bytes + model_bytes + work_bytes; }
};
// The estimate for a solve; resource_exhausted when it exceeds the budget. Allocates nothing.
Result<MemoryEstimate> estimate_memory(const ProblemSpec& spec, const SolveOptions& options, int channels);

struct SolveSummary {
  std::string method, model, solver, start, targets;
  Termination termination = Termination::kIterationLimit;
  int iterations = 0;   // iterations run (per channel)
  int channels = 1;
  // Weighted RMS residual sqrt(|W (b - P l)|^2 / rows) after each iteration, channel 0 (the first
  // entry is the start's).
  std::vector<double> residual_history;
  std::int64_t rows = 0, cols = 0;  // of the (squeezed) problem per channel
  int views = 0;
  std::vector<double> focal_depths_d;
  double setup_s = 0;   // model build and targets
  double targets_s = 0; // of which the targets
  // Share of the target tiles rendered: below 1 when a stream's fast targets re-rendered only the
  // tiles a change of the scene reaches (Solver's second and later solves).
  double targets_tile_fraction = 1;
  // A stream's solve warm-started from the layers the previous solve ended on begins with that
  // solve's last product P x instead of computing it (one apply fewer; the same bits).
  bool start_product_reused = false;
  // options.skip_unchanged / skip_empty: whether this solve updated a block, what its rows came
  // from ("changed rows" or "lit rows"), its rows and layer pixels (per channel), or why it updated
  // everything.
  bool block_update = false;
  std::string block_from;
  std::int64_t block_rows = 0, block_cols = 0;
  std::string block_refused;
  double solve_s = 0;   // iterations
  double time_s = 0;    // all of it
  MemoryEstimate memory;
  std::uint64_t peak_memory_estimate_bytes = 0;
};

struct SolveResult {
  std::vector<cv::Mat> layers;  // one per layer in rig order, CV_32FC1 or CV_32FC3, linear in [0, 1]
  SolveSummary summary;
};

// Validates spec and options, estimates memory (refusing before allocation), renders the targets,
// builds the model, and solves.
Result<SolveResult> solve(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options);

// For repeated solves with one geometry (streaming): the model is built once; each solve renders the
// scene's targets and runs the iterations, optionally warm-started from the previous layers.
namespace detail {
// skip_unchanged's rows of each block frame, from the rows whose targets changed: this frame's and
// those of the settle_frames - 1 frames before it, and this frame's share of the refresh cycle,
// rows [a, a + n) of every view, n = ceil(refresh_share R), a advancing by n each frame (wrapping
// at R). Returns their union as ascending, disjoint runs (rows v * R + r, clipped to the views).
class BlockRowCycle {
 public:
  std::vector<IndexRange> next(const std::vector<IndexRange>& changed, std::int64_t R, int views, int settle_frames, double refresh_share);

 private:
  std::int64_t cursor_ = 0;                     // where the next refresh share starts, from a view's start
  std::deque<std::vector<IndexRange>> recent_;  // the changed rows of the last settle_frames - 1 frames
  std::vector<std::uint8_t> marks_;             // scratch: one byte per row
};
}  // namespace detail

class Solver {
 public:
  static Result<std::unique_ptr<Solver>> create(const ProblemSpec& spec, const SolveOptions& options);
  ~Solver();
  // `warm_start`: overrides options.start with these layers when non-null. `targets_rendered`:
  // the scene's targets are those render_targets(scene) rendered just before (the call right
  // before this one); FailedPrecondition where it was not (or of another channel count).
  Result<SolveResult> solve(const Scene& scene, const std::vector<cv::Mat>* warm_start = nullptr, bool targets_rendered = false);
  // Fast targets of a model-based solve only: renders the scene's targets with the solver's own
  // incremental renderer (the one its later solves use) and says what it rendered. Why: a stream
  // that looks at its targets before it decides to solve (AdaptiveStream) then renders each frame
  // once, not once to look and once to solve. FailedPrecondition for other targets or blend.
  Result<detail::FastTargetReport> render_targets(const Scene& scene);
  // Forgets the renderer's frame: the next render is in full (a stream whose solve failed).
  void reset_targets();
  const ForwardModel* model() const;  // null for blend
  const ProblemSpec& spec() const;
  const SolveOptions& options() const;
  // SolveOptions::skip_unchanged for the solves from now on. Why: a stream of a moving scene takes
  // its changed frames as blocks, and solves a still frame in full so that it goes on converging
  // everywhere (the daemon's stream.start "patched").
  void set_skip_unchanged(bool on);

 private:
  Solver();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Linear depth-weighted blending (the closed-form baseline and the default start): the scene seen
// from the resting pupil centre through each layer pixel, its colour split between the two layers
// that bracket its depth in proportion to dioptric distance (nearest layer only outside the range).
Result<std::vector<cv::Mat>> linear_blend(const Scene& scene, const optics::LayerStack& stack);

// linear_blend(scene, stack), recomputed only at the layer pixels whose pinhole ray meets a scene
// pixel that differs from previous_scene's (previous_blend: linear_blend(previous_scene, stack));
// everywhere else previous_blend is copied. The same values as linear_blend(scene) bit for bit (a
// pixel's blend depends on that pixel's ray alone). A scene of another structure (planes, sizes,
// depths, fields of view, channels, alpha) is blended in full. Why: a stream's moving object
// changes a few per cent of the layer pixels, and the full blend of a 700 x 350 frame costs tens
// of milliseconds.
Result<std::vector<cv::Mat>> update_linear_blend(const Scene& previous_scene, const std::vector<cv::Mat>& previous_blend, const Scene& scene,
                                                 const optics::LayerStack& stack);

// The start of a stream's next frame when the scene moves: the previous frame's solved layers where
// the scene's linear blend did not change, this frame's blend where it did, the changed region
// grown by `margin_px` layer pixels (the solved layers carry an edge's defocus compensation a few
// pixels beyond it). Why: from the previous layers alone, a realtime frame's five SART iterations
// leave a moving object ghosting where it was, frame after frame (docs/PERFORMANCE.md). Layers
// and blends: one per layer, each of one size and type per layer; margin_px in [0, 64].
// `patched_fraction` (optional): the share of layer pixels that took the blend.
Result<std::vector<cv::Mat>> patched_warm_start(const std::vector<cv::Mat>& previous_layers, const std::vector<cv::Mat>& previous_blend,
                                                const std::vector<cv::Mat>& blend, int margin_px, double* patched_fraction = nullptr);

}  // namespace fro::solver
