// --preset realtime|balanced|reference: points on the measured speed/quality front
// (docs/PERFORMANCE.md, "Presets"). A preset sets the knobs the trade table varies (model, solver,
// iterations, pupil samples, retinal resolution, focal depths and gazes, weights) and leaves the rest
// (layers, eye, method, start, threads) as the caller set them; flags given after it override it.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "solver/problem.h"
#include "solver/solve.h"

namespace fro::solver {

enum class Preset {
  kRealtime,   // streaming: the fast model, few iterations, a coarse retina
  kBalanced,   // interactive: the fast model, SART, 30 iterations at the full retina
  kReference,  // the paper's offline problem: exact model, SART, 100 iterations, 11 x 11 samples
};
std::string to_string(Preset p);
Result<Preset> parse_preset(const std::string& text);  // "realtime" | "balanced" | "reference"

// The knobs one preset sets.
struct PresetKnobs {
  ModelKind model;
  TargetKind targets;
  SolverKind solver;
  int iterations;
  int pupil_samples;
  int retina_width, retina_height;  // over the retina's field of view, which stays as it is
  int focal_count;                  // auto focal depths (ProblemSpec::auto_focal_count)
  int gaze_count;                   // horizontal gazes over [-15, 15] deg
  WeightKind weights;
};
PresetKnobs preset_knobs(Preset p);

// Applies the preset. Explicit focal depths in `spec` are replaced by the preset's auto set.
void apply_preset(Preset p, ProblemSpec* spec, SolveOptions* options);

// {"preset":..,"model":..,...} for reports.
nlohmann::json describe(Preset p);

}  // namespace fro::solver
