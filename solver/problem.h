// The problem: which display, which eye, which retinal images at which gazes and focal depths, and
// how the retina is weighted (Eq. 5). validate() refuses impossible requests before any allocation.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "optics/layer_stack.h"
#include "optics/sampling.h"
#include "optics/viewer.h"

namespace fro::solver {

struct Scene;

// Eq. 5 (optics.md "Weights"). uniform: w = 1. step: w = 1 within the central fovea, rows outside are
// dropped from the problem. acuity: w = (omega_0 / omega(e))^2 with omega(e) = omega_0 + m e.
enum class WeightKind { kUniform, kStep, kAcuity };
std::string to_string(WeightKind kind);
Result<WeightKind> parse_weight_kind(const std::string& text);

struct WeightParams {
  double fovea_half_angle_deg = 4.0;  // step: w = 1 for eccentricity <= this (the central 8 deg)
  double mar0_deg = 1.0 / 48.0;       // omega_0
  double mar_slope = 0.0275;          // m, deg of MAR per deg of eccentricity
  // Rows whose weight is below this are dropped from the solve (0: keep every row of non-zero
  // weight). Why: acuity weights fall to 0.002 at 15 deg, so most rows carry almost nothing and
  // cost as much as the fovea's. The metrics always weigh the whole retina.
  double min_row_weight = 0.0;
};
Status validate(const WeightParams& p);

// The weight of every retinal pixel (row-major, retina.width * retina.height), and its eccentricity.
// The retina is centred on the gaze axis, so these are the same for every gaze.
double retinal_eccentricity_deg(const optics::ImageSampling& retina, int col, int row);
std::vector<float> retinal_weights(const optics::ImageSampling& retina, WeightKind kind, const WeightParams& params);

struct ProblemSpec {
  optics::LayerStack stack = optics::LayerStack::paper_system2();
  optics::ViewerModel eye = optics::ViewerModel::paper_eye();
  optics::ImageSampling retina{1200, 600, 38.0, 19.0};
  std::vector<optics::Gaze> gazes = horizontal_gazes(-15, 15, 5);
  // Focal depths of the eye (diopters). Empty: auto, `auto_focal_count` depths spread evenly from the
  // nearest to the farthest of the layers and the scene's planes (resolve_focal_depths).
  std::vector<double> focal_depths_d;
  int auto_focal_count = 5;
  int pupil_samples = 11;  // N of the N x N grid clipped to the pupil disk; 1 = pinhole
  // Optional per focal depth and layer: pupil_samples_by_focus_layer[a][j] per side for layer j of
  // the views focused at focal_depths_d[a] (needs explicit focal_depths_d; one row per depth, one
  // entry per layer, each in [1, pupil_samples]: pupil_samples stays the largest count, which the
  // exact targets and the memory estimate use). Empty: pupil_samples everywhere.
  std::vector<std::vector<int>> pupil_samples_by_focus_layer;
  WeightKind weights = WeightKind::kStep;
  WeightParams weight_params;
  // Memory the solve may use (targets, model, work buffers). 0: 75 % of physical memory.
  std::uint64_t memory_budget_bytes = 0;

  static std::vector<optics::Gaze> horizontal_gazes(double from_deg, double to_deg, double step_deg);
};

// Cheap checks only (no allocation): layers, eye, retina, gazes, focal depths, pupil samples, and
// that the sizes stay within int32 indices. Memory against the budget is checked by the solver's
// estimate (solve.h), which knows the method and the model.
Status validate(const ProblemSpec& spec);

// Pupil samples per side of each layer for the views at focal index `focal_index`: the row of
// pupil_samples_by_focus_layer, or pupil_samples for every layer.
std::vector<int> layer_pupil_samples(const ProblemSpec& spec, size_t focal_index);

// The focal set: spec.focal_depths_d if given, else the auto set (scene may be null).
std::vector<double> resolve_focal_depths(const ProblemSpec& spec, const Scene* scene);

// The memory budget in bytes after resolving 0 to the machine's.
std::uint64_t effective_memory_budget(const ProblemSpec& spec);

// solution.json pieces: the rig (layers), the eye, the retina and the views.
nlohmann::json to_json(const ProblemSpec& spec);
// Reads what to_json wrote (strict: unknown keys refused); `path` names the source in messages.
Result<ProblemSpec> problem_from_json(const nlohmann::json& json, const std::string& path);

}  // namespace fro::solver
