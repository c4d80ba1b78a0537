// --adaptive: derive the problem from the scene, so that nothing is modelled that the scene does not
// need, and say what was chosen (issue 4, "Model only what a scene requires").
//
//   focal depths   only where the scene has content: the visible-depth histogram (seen from the
//                  resting pupil, front to back) keeps a candidate focal depth when enough of the
//                  scene lies in its cell (the candidates are the full problem's focal set)
//   pupil samples  per layer and focus from the blur radius rho |d_j - f| in layer pixels, so that
//                  neighbouring samples land about one layer pixel apart
//                  (ProblemSpec::pupil_samples_by_focus_layer; the models sample each layer of a
//                  view on its own grid, View::layer_samples); auto leaves the fast model's
//                  sampling as it is (its products cost the same at any sampling)
//   rows           only rows that carry weight: step weights drop the rest already; with acuity
//                  weights the lightest rows leave the solve while together they carry at most
//                  max_dropped_weight_share of a view's weight (WeightParams::min_row_weight)
//   empty views    a gaze whose fovea (step weights) sees no content at any focus is skipped: its
//                  rows would only ask for black where the start is already black
//   empty tiles    inside a view, the rows whose target is black (and stays black from the start)
//                  are left out of the solve: only the layer pixels the lit rows see are updated,
//                  from the rows that see them (SolveOptions::skip_empty, lossless; SART with the
//                  fast model, the one with block products)
//   channels       one for a grey scene
//   streaming      an unchanged frame is not solved again (AdaptiveStream); with fast targets
//                  neither is a changed frame whose targets did not change (no view's kept rows
//                  see the change), found by re-rendering only the tiles the change can reach
//                  (detail::FastTargetRenderer); with SolveOptions::skip_unchanged a warm frame's
//                  solve updates only the layer pixels its changed rows see (block-coordinate SART)
//
// What the solver's API cannot express yet is reported in `AdaptivePlan::limits`, with the hook it
// needs (block products of the exact model, for its empty tiles).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"
#include "solver/fast_target_renderer.h"
#include "solver/problem.h"
#include "solver/scene.h"
#include "solver/solve.h"

namespace fro::solver {

struct AdaptiveOptions {
  bool select_focal_depths = true;
  bool select_pupil_samples = true;
  // The pupil-sample choice only for the exact model (with the fast model the full sampling is
  // kept). Why: the fast model's products cost the same at any sampling (its kernels are the
  // footprints' pixels), so fewer samples only lose quality: on the full-field RGB-D scene at the
  // panel's size, 5x5 lost 0.113 dB at 0.96x the time, 7x7 gained 0.047 dB at 1.00x
  // (docs/PERFORMANCE.md, session 9). auto sets it.
  bool pupil_samples_for_exact_model_only = false;
  bool skip_empty_views = true;
  // Empty tiles inside a view: the solve updates only the layer pixels the lit rows see
  // (SolveOptions::skip_empty; lossless, and taken by SART with the fast model only).
  bool skip_empty_tiles = true;
  // A focal depth is kept when at least this fraction of the visible scene lies in its cell.
  double min_depth_fraction = 0.02;
  // Pupil samples per side N >= samples_per_blur_px * (blur diameter in layer pixels), at least
  // min_pupil_samples (and at most the full problem's count).
  double samples_per_blur_px = 1.0;
  int min_pupil_samples = 1;
  // Acuity weights: drop the lowest-weight rows (WeightParams::min_row_weight) while together they
  // carry at most this share of a view's total weight (0: keep every row). Only when the problem
  // sets no floor of its own. 8 %: what floor 0.003 drops on the 38 x 19 deg retina, the largest
  // floor measured to lose nothing (0.01 drops 31 % and lost 0.48 dB; docs/PERFORMANCE.md).
  bool select_row_floor = true;
  double max_dropped_weight_share = 0.08;
  // Content below this (linear light, alpha-weighted) counts as empty.
  double empty_level = 1e-3;
  // Extra angle around the fovea when deciding that a view is empty (pupil swim, blur), degrees.
  double empty_margin_deg = 1.5;
  // A scene covering less of the field than this (DepthHistogram::covered) keeps every candidate
  // focal depth and the full pupil sampling; only the empty-view and channel choices apply. Why:
  // on an object filling 10 % of the field on black, fitting its one depth lost 1.37 dB and two
  // pupil samples instead of eleven 0.13 dB of worst-gaze F_PSNR, skipping the empty views nothing
  // (docs/PERFORMANCE.md). 0 lets every choice apply to every scene; fro solve's auto uses 0.5.
  double min_covered_for_scene_choices = 0;
  // Directions sampled over the rig's field for the histogram and the emptiness test.
  int probe_width = 190, probe_height = 95;
};
Status validate(const AdaptiveOptions& o);

// `fro solve --adaptive auto` (the default): the choices measured to lose 0.1 dB or less of
// worst-gaze F_PSNR on every scene tried: pupil samples from the blur radius but at least 4 per
// side (2 and 3 lost 0.15-0.17 dB where the blur spans a layer pixel or two) and only for the
// exact model, empty views, empty tiles (lossless), one channel for grey, the acuity row floor,
// and min_covered_for_scene_choices = 0.5. Not the focal-depth choice: fitting
// only the focal depths where the scene has content lost 1.37 dB on an object on black and, on the
// paper's Fig. 4 case (layers 1.2 D apart), 6 dB in the fovea together with the fewer pupil
// samples the one kept focus then needs (docs/PERFORMANCE.md, "Adaptive").
AdaptiveOptions auto_adaptive_options();

// The visible scene seen from the resting pupil: fraction of the field's directions whose front-most
// content lies at each plane depth (alpha composited front to back; what shows through is counted
// behind). Depths ascending; fractions sum to the covered part of the field (<= 1).
struct DepthHistogram {
  std::vector<double> depth_d;
  std::vector<double> fraction;
  double covered = 0;  // fraction of directions with any content
};
DepthHistogram visible_depth_histogram(const Scene& scene, const optics::LayerStack& stack, const AdaptiveOptions& o = {});

// The largest row-weight floor whose dropped rows (w < floor) carry at most `max_share` of the
// weights' total; 0 when not even the lightest row fits. `dropped_share` (optional) receives theirs.
double row_floor_for_weight_share(const std::vector<float>& weights, double max_share, double* dropped_share = nullptr);

// The blur radius on layer `layer` of an eye focused at focus_d, in that layer's pixels.
double blur_radius_layer_px(const optics::ViewerModel& eye, const optics::Layer& layer, double focus_d);
// Pupil samples per side that sample that blur at about one layer pixel (clamped to [1, max_samples]).
int pupil_samples_for_blur(double blur_radius_px, double samples_per_blur_px, int max_samples);

struct AdaptivePlan {
  ProblemSpec spec;       // the derived problem (focal depths resolved, gazes, pupil samples)
  SolveOptions options;   // unchanged today; the place for future per-scene solver choices
  // What was chosen, and from what.
  DepthHistogram histogram;
  std::vector<double> candidate_focal_d, focal_content_fraction;  // per candidate
  std::vector<double> focal_depths_d;                              // kept
  // Needed pupil samples per side, [kept focus][layer], from the blur radius; with the pupil-sample
  // choice, spec.pupil_samples_by_focus_layer (left empty when every entry is the same).
  std::vector<std::vector<int>> samples_needed;
  int pupil_samples = 0;  // spec.pupil_samples: the largest need (the exact targets use it)
  std::vector<optics::Gaze> candidate_gazes, gazes;
  int channels = 3;
  // Acuity weights: the floor chosen (0: none) and the share of a view's weight its dropped rows carry.
  double min_row_weight = 0, dropped_weight_share = 0;
  std::int64_t full_rows = 0, rows = 0;  // weighted rows of the full and the derived problem
  // Work relative to the full problem (rows x pupil samples summed over the layers), a
  // model-independent estimate (the exact model's cost; the fast model's blur is per layer too).
  double work_ratio = 1;
  std::vector<std::string> limits;  // what could not be modelled away, and the solver hook it needs
  std::vector<std::string> notes;   // choices the plan declined, and why

  nlohmann::json to_json() const;
};

Result<AdaptivePlan> plan_adaptive(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options,
                                   const AdaptiveOptions& adaptive = {});

// plan_adaptive, then solve the derived problem. `plan` (optional) receives the plan.
Result<SolveResult> solve_adaptive(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options,
                                   const AdaptiveOptions& adaptive = {}, AdaptivePlan* plan = nullptr);

// Streaming: frames of one geometry. A frame whose scene equals the previous one (same planes, same
// pixels) is not solved again. With fast targets (SolveOptions::targets), the stream also renders
// each changed frame's targets incrementally (only the tiles the change reaches); a frame whose
// targets come out unchanged is not solved again either, and a solved frame's targets are rendered
// once (Solver::render_targets, then the solve uses them). Any other frame is solved warm-started
// from the previous layers.
class AdaptiveStream {
 public:
  static Result<std::unique_ptr<AdaptiveStream>> create(const ProblemSpec& spec, const SolveOptions& options);
  struct Frame {
    std::vector<cv::Mat> layers;
    bool reused = false;           // unchanged: the previous layers, no solve
    double changed_fraction = 1;   // of the scene's pixels (max over planes)
    bool targets_tracked = false;  // fast targets: `targets` says what the incremental render did
    detail::FastTargetReport targets;
    SolveSummary summary;          // of the solve (empty when reused)
  };
  Result<Frame> next(const Scene& scene);

 private:
  AdaptiveStream() = default;
  std::unique_ptr<Solver> solver_;
  bool track_targets_ = false;  // fast targets: the solver's renderer says what changed
  std::optional<Scene> previous_scene_;
  std::vector<cv::Mat> previous_layers_;
};

// Fraction of pixels that differ between two scenes of the same structure (1 when the structure
// differs: plane count, sizes or depths).
double scene_changed_fraction(const Scene& a, const Scene& b);

}  // namespace fro::solver
