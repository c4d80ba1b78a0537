#include "solver/presets.h"

namespace fro::solver {

std::string to_string(Preset p) {
  switch (p) {
    case Preset::kRealtime: return "realtime";
    case Preset::kBalanced: return "balanced";
    case Preset::kReference: return "reference";
  }
  return "reference";
}

Result<Preset> parse_preset(const std::string& t) {
  if (t == "realtime") return Preset::kRealtime;
  if (t == "balanced") return Preset::kBalanced;
  if (t == "reference") return Preset::kReference;
  return InvalidArgument("preset: expected realtime|balanced|reference, got '" + t + "'");
}

// The values come from the trade table (docs/PERFORMANCE.md). balanced first used FISTA, which
// measured 29.7 dB worst-gaze F_PSNR (dominated: FISTA fits the fovea faster, at the periphery's
// expense); it now uses SART, the table's `model: fast` point.
PresetKnobs preset_knobs(Preset p) {
  switch (p) {
    case Preset::kRealtime:
      // Fast targets: on the realtime case 2.3x the solves per second at no loss (docs/PERFORMANCE.md).
      return {ModelKind::kFast, TargetKind::kFast, SolverKind::kFista, 5, 5, 700, 350, 3, 7, WeightKind::kStep};
    case Preset::kBalanced:
      return {ModelKind::kFast, TargetKind::kExact, SolverKind::kSart, 30, 7, 1200, 600, 5, 7, WeightKind::kStep};
    case Preset::kReference:
      return {ModelKind::kExact, TargetKind::kExact, SolverKind::kSart, 100, 11, 1200, 600, 5, 7, WeightKind::kStep};
  }
  return preset_knobs(Preset::kReference);
}

void apply_preset(Preset p, ProblemSpec* spec, SolveOptions* options) {
  const PresetKnobs k = preset_knobs(p);
  options->model = k.model;
  options->targets = k.targets;
  options->solver = k.solver;
  options->iterations = k.iterations;
  spec->pupil_samples = k.pupil_samples;
  spec->retina.width = k.retina_width;
  spec->retina.height = k.retina_height;
  spec->focal_depths_d.clear();
  spec->auto_focal_count = k.focal_count;
  const double step = k.gaze_count > 1 ? 30.0 / (k.gaze_count - 1) : 30.0;
  spec->gazes = k.gaze_count > 1 ? ProblemSpec::horizontal_gazes(-15, 15, step) : std::vector<optics::Gaze>{{0, 0}};
  spec->weights = k.weights;
}

nlohmann::json describe(Preset p) {
  const PresetKnobs k = preset_knobs(p);
  return {{"preset", to_string(p)},
          {"model", to_string(k.model)},
          {"targets", to_string(k.targets)},
          {"solver", to_string(k.solver)},
          {"iterations", k.iterations},
          {"pupil_samples", k.pupil_samples},
          {"retina", {k.retina_width, k.retina_height}},
          {"focal_count", k.focal_count},
          {"gaze_count", k.gaze_count},
          {"weights", to_string(k.weights)}};
}

}  // namespace fro::solver
