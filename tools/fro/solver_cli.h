// Rig and view options shared by `fro solve`, `fro contrast` and `fro render-retina` (header-only:
// the fro/ glob compiles only the cmd_*.cpp files that include it).
#pragma once

#include <sys/resource.h>

#include <cmath>
#include <functional>
#include <string>

#include "core/json_fields.h"
#include "solver/problem.h"
#include "solver/solution_io.h"
#include "tools/cli/command.h"
#include "tools/cli/parse.h"

namespace fro::solver_cli {

inline double peak_rss_mb() {
  struct rusage ru {};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

// User + system CPU seconds of this process so far (on a shared machine, steadier than wall time).
inline double cpu_seconds() {
  struct rusage ru {};
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec + 1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

// --rig FILE: a solution.json (its "problem"), or {"rig":{"layers":[{"depth_d":..,"res":[W,H],
// "fov_deg":[x,y]}]}, "eye":{...}, "retina":{...}} with eye and retina optional.
inline Result<solver::ProblemSpec> apply_rig_file(const std::string& path, solver::ProblemSpec base) {
  FRO_ASSIGN_OR_RETURN(nlohmann::json j, read_json_file(path, 4u << 20));
  if (j.is_object() && j.contains("problem")) return solver::problem_from_json(j["problem"], path + ": problem");
  nlohmann::json full = solver::to_json(base);
  JsonFields f(j, "");
  if (f.has("rig")) full["rig"] = f.object("rig");
  if (f.has("eye")) full["eye"] = f.object("eye");
  if (f.has("retina")) full["retina"] = f.object("retina");
  FRO_RETURN_IF_ERROR(f.finish().with_context(path));
  return solver::problem_from_json(full, path);
}

struct RigFlags {
  std::string rig, layers_d, layers_res, fov, retina_res, gazes, focus = "auto", pupil_mm, axis_mm;
  int pupil_samples = -1;

  void declare(cli::Options& o, bool with_views) {
    o.option("--rig", &rig, "Rig file (JSON: rig layers, eye, retina; or a solution.json)");
    o.option("--layers-d", &layers_d, "Layer depths in diopters, rig order (default 1.0,0.4: the paper's system 2)");
    o.option("--layers-res", &layers_res, "Layer resolution WxH (default 700x350)");
    o.option("--fov-deg", &fov, "Field of view of layers and retina, XxY degrees (default 38x19)");
    o.option("--retina-res", &retina_res, "Retinal image resolution WxH (default 1200x600)");
    o.option("--pupil-mm", &pupil_mm, "Pupil radius in mm (default 4)");
    o.option("--axis-mm", &axis_mm, "Rotation-axis distance behind the pupil, mm (default 12.5)");
    if (with_views) {
      o.option("--gazes-deg", &gazes, "Horizontal gazes FROM:TO:STEP or a list (default -15:15:5)");
      o.option("--focus-d", &focus, "Focal depths: auto (5 from the nearest to the farthest layer/plane) or a list");
      o.option("--pupil-samples", &pupil_samples, "Pupil samples per side, N x N clipped to the disk (default 11)");
    }
  }

  // `base`: the defaults, or the problem a layers folder was solved for. `before_flags` (a preset)
  // runs after the rig file and before the explicit flags, so flags override it.
  Result<solver::ProblemSpec> build(solver::ProblemSpec base,
                                    const std::function<void(solver::ProblemSpec*)>& before_flags = {}) const {
    solver::ProblemSpec s = std::move(base);
    if (!rig.empty()) {
      FRO_ASSIGN_OR_RETURN(s, apply_rig_file(rig, s));
    }
    if (before_flags) before_flags(&s);
    optics::ImageSampling ls = s.stack.layers.front().sampling;
    if (!fov.empty()) {
      FRO_ASSIGN_OR_RETURN(auto f, cli::parse_pair(fov, "--fov-deg"));
      ls.fov_x_deg = f.first, ls.fov_y_deg = f.second;
      s.retina.fov_x_deg = f.first, s.retina.fov_y_deg = f.second;
    }
    if (!layers_res.empty()) {
      FRO_ASSIGN_OR_RETURN(auto r, cli::parse_size(layers_res, "--layers-res"));
      ls.width = r.first, ls.height = r.second;
    }
    if (!layers_d.empty()) {
      FRO_ASSIGN_OR_RETURN(auto d, cli::parse_list(layers_d, "--layers-d"));
      s.stack = optics::LayerStack::with_depths(d, ls);
    } else if (!fov.empty() || !layers_res.empty()) {
      for (auto& l : s.stack.layers) l.sampling = ls;
    }
    if (!retina_res.empty()) {
      FRO_ASSIGN_OR_RETURN(auto r, cli::parse_size(retina_res, "--retina-res"));
      s.retina.width = r.first, s.retina.height = r.second;
    }
    if (!pupil_mm.empty()) {
      FRO_ASSIGN_OR_RETURN(double v, cli::parse_number(pupil_mm, "--pupil-mm"));
      if (v < 0) return InvalidArgument("--pupil-mm: must be >= 0, got " + pupil_mm);
      s.eye.pupil_radius_m = v / 1000.0;
    }
    if (!axis_mm.empty()) {
      FRO_ASSIGN_OR_RETURN(double v, cli::parse_number(axis_mm, "--axis-mm"));
      if (v < 0) return InvalidArgument("--axis-mm: must be >= 0, got " + axis_mm);
      s.eye.axis_distance_m = v / 1000.0;
    }
    if (!gazes.empty()) {
      FRO_ASSIGN_OR_RETURN(auto g, cli::parse_range_or_list(gazes, "--gazes-deg"));
      s.gazes.clear();
      for (double x : g) s.gazes.push_back({x, 0});
    }
    if (focus != "auto" && !focus.empty()) {
      FRO_ASSIGN_OR_RETURN(s.focal_depths_d, cli::parse_range_or_list(focus, "--focus-d"));
    }
    if (pupil_samples >= 0) s.pupil_samples = pupil_samples;
    FRO_RETURN_IF_ERROR(solver::validate(s));
    return s;
  }
};

}  // namespace fro::solver_cli
