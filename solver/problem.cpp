#include "solver/problem.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>

#include "core/json_fields.h"
#include "solver/scene.h"

namespace fro::solver {

std::string to_string(WeightKind kind) {
  switch (kind) {
    case WeightKind::kUniform: return "uniform";
    case WeightKind::kStep: return "step";
    case WeightKind::kAcuity: return "acuity";
  }
  return "?";
}

Result<WeightKind> parse_weight_kind(const std::string& t) {
  if (t == "uniform") return WeightKind::kUniform;
  if (t == "step") return WeightKind::kStep;
  if (t == "acuity") return WeightKind::kAcuity;
  return InvalidArgument("weights: expected uniform|step|acuity, got '" + t + "'");
}

Status validate(const WeightParams& p) {
  if (!std::isfinite(p.fovea_half_angle_deg) || p.fovea_half_angle_deg <= 0 || p.fovea_half_angle_deg >= 90)
    return InvalidArgument("weights: fovea_half_angle_deg must be in (0, 90), got " + std::to_string(p.fovea_half_angle_deg));
  if (!std::isfinite(p.mar0_deg) || p.mar0_deg <= 0)
    return InvalidArgument("weights: mar0_deg must be > 0, got " + std::to_string(p.mar0_deg));
  if (!std::isfinite(p.mar_slope) || p.mar_slope < 0)
    return InvalidArgument("weights: mar_slope must be >= 0, got " + std::to_string(p.mar_slope));
  if (!std::isfinite(p.min_row_weight) || p.min_row_weight < 0 || p.min_row_weight >= 1)
    return InvalidArgument("weights: min_row_weight must be in [0, 1), got " + std::to_string(p.min_row_weight));
  return Status::Ok();
}

double retinal_eccentricity_deg(const optics::ImageSampling& retina, int col, int row) {
  const double u = retina.u_of_col(col), v = retina.v_of_row(row);
  // Angle between (u, v, 1) and the axis (0, 0, 1) in the eye frame.
  return optics::rad_to_deg(std::atan(std::sqrt(u * u + v * v)));
}

std::vector<float> retinal_weights(const optics::ImageSampling& retina, WeightKind kind, const WeightParams& p) {
  std::vector<float> w(static_cast<size_t>(retina.pixel_count()), 1.f);
  if (kind == WeightKind::kUniform) return w;
  for (int r = 0; r < retina.height; ++r)
    for (int c = 0; c < retina.width; ++c) {
      const double e = retinal_eccentricity_deg(retina, c, r);
      float& x = w[static_cast<size_t>(r) * retina.width + c];
      if (kind == WeightKind::kStep) {
        x = e <= p.fovea_half_angle_deg ? 1.f : 0.f;
      } else {
        const double omega = p.mar0_deg + p.mar_slope * e;
        x = static_cast<float>((p.mar0_deg / omega) * (p.mar0_deg / omega));
      }
    }
  return w;
}

std::vector<optics::Gaze> ProblemSpec::horizontal_gazes(double from_deg, double to_deg, double step_deg) {
  std::vector<optics::Gaze> g;
  if (!(step_deg > 0) || to_deg < from_deg) return {{from_deg, 0}};
  for (int i = 0;; ++i) {
    const double v = from_deg + i * step_deg;
    if (v > to_deg + step_deg * 1e-9 || i > 10000) break;
    g.push_back({std::abs(v) < 1e-12 ? 0.0 : v, 0});
  }
  return g;
}

Status validate(const ProblemSpec& s) {
  FRO_RETURN_IF_ERROR(optics::validate(s.stack));
  if (s.stack.blend != optics::LayerBlend::kAdditive)
    return Unsupported("layer stack: attenuating layers are not solved yet (additive only)");
  FRO_RETURN_IF_ERROR(optics::validate(s.eye));
  FRO_RETURN_IF_ERROR(optics::validate(s.retina, "retina"));
  if (s.gazes.empty()) return InvalidArgument("gazes: needs at least one gaze");
  if (s.gazes.size() > 4096) return InvalidArgument("gazes: more than 4096 gazes");
  for (const auto& g : s.gazes) FRO_RETURN_IF_ERROR(optics::validate(g));
  for (size_t i = 0; i < s.focal_depths_d.size(); ++i) {
    const double f = s.focal_depths_d[i];
    if (std::isnan(f)) return InvalidArgument("focal_depths_d[" + std::to_string(i) + "]: is NaN");
    if (!std::isfinite(f) || f < 0 || f > 1000)
      return InvalidArgument("focal_depths_d[" + std::to_string(i) + "]: must be in [0, 1000] diopters, got " + std::to_string(f));
  }
  if (s.focal_depths_d.size() > 256) return InvalidArgument("focal_depths_d: more than 256 depths");
  if (s.focal_depths_d.empty() && (s.auto_focal_count < 1 || s.auto_focal_count > 256))
    return InvalidArgument("auto_focal_count: must be in [1, 256], got " + std::to_string(s.auto_focal_count));
  if (s.pupil_samples < 1 || s.pupil_samples > 64)
    return InvalidArgument("pupil_samples: must be in [1, 64], got " + std::to_string(s.pupil_samples));
  if (!s.pupil_samples_by_focus_layer.empty()) {
    const auto& by = s.pupil_samples_by_focus_layer;
    if (s.focal_depths_d.empty())
      return InvalidArgument("pupil_samples_by_focus_layer: needs explicit focal_depths_d (its rows follow them)");
    if (by.size() != s.focal_depths_d.size())
      return InvalidArgument("pupil_samples_by_focus_layer: has " + std::to_string(by.size()) + " rows for " +
                             std::to_string(s.focal_depths_d.size()) + " focal depths");
    for (size_t a = 0; a < by.size(); ++a) {
      const std::string at = "pupil_samples_by_focus_layer[" + std::to_string(a) + "]";
      if (by[a].size() != s.stack.layers.size())
        return InvalidArgument(at + ": has " + std::to_string(by[a].size()) + " entries for " +
                               std::to_string(s.stack.layers.size()) + " layers");
      for (size_t j = 0; j < by[a].size(); ++j)
        if (by[a][j] < 1 || by[a][j] > s.pupil_samples)
          return InvalidArgument(at + "[" + std::to_string(j) + "]: must be in [1, pupil_samples = " + std::to_string(s.pupil_samples) +
                                 "], got " + std::to_string(by[a][j]));
    }
  }
  FRO_RETURN_IF_ERROR(validate(s.weight_params));
  // Indices are int32: refuse sizes beyond them before anything is allocated.
  std::int64_t cols = 0;
  for (const auto& l : s.stack.layers) cols += l.sampling.pixel_count();
  if (cols >= (std::int64_t{1} << 31) || s.retina.pixel_count() >= (std::int64_t{1} << 31))
    return ResourceExhausted("problem: " + std::to_string(cols) + " layer pixels / " +
                             std::to_string(s.retina.pixel_count()) + " retinal pixels exceed 32-bit indices");
  return Status::Ok();
}

std::vector<int> layer_pupil_samples(const ProblemSpec& spec, size_t focal_index) {
  if (focal_index < spec.pupil_samples_by_focus_layer.size()) return spec.pupil_samples_by_focus_layer[focal_index];
  return std::vector<int>(spec.stack.layers.size(), spec.pupil_samples);
}

std::vector<double> resolve_focal_depths(const ProblemSpec& spec, const Scene* scene) {
  if (!spec.focal_depths_d.empty()) return spec.focal_depths_d;
  double lo = 1e300, hi = -1e300;
  for (const auto& l : spec.stack.layers) lo = std::min(lo, l.depth_d), hi = std::max(hi, l.depth_d);
  if (scene)
    for (double d : scene->depths_d()) lo = std::min(lo, d), hi = std::max(hi, d);
  if (lo > hi) return {0.0};
  const int n = spec.auto_focal_count;
  if (n == 1 || hi == lo) return {0.5 * (lo + hi)};
  std::vector<double> f;
  for (int i = 0; i < n; ++i) f.push_back(lo + (hi - lo) * i / (n - 1));
  return f;
}

std::uint64_t effective_memory_budget(const ProblemSpec& spec) {
  if (spec.memory_budget_bytes > 0) return spec.memory_budget_bytes;
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return std::uint64_t{4} << 30;
  return static_cast<std::uint64_t>(0.75 * static_cast<double>(pages) * static_cast<double>(page));
}

namespace {
nlohmann::json sampling_json(const optics::ImageSampling& s) {
  return {{"res", {s.width, s.height}}, {"fov_deg", {s.fov_x_deg, s.fov_y_deg}}};
}
optics::ImageSampling read_sampling(JsonFields& f) {
  optics::ImageSampling s;
  std::vector<double> res = f.numbers("res", {1, 1e6});
  std::vector<double> fov = f.numbers("fov_deg", {0, 180, true});
  if (f.ok() && res.size() != 2) f.fail("res", "must be [width, height]");
  if (f.ok() && fov.size() != 2) f.fail("fov_deg", "must be [x_deg, y_deg]");
  if (!f.ok()) return s;
  if (res[0] != std::floor(res[0]) || res[1] != std::floor(res[1])) f.fail("res", "must be whole pixel counts");
  s.width = static_cast<int>(res[0]);
  s.height = static_cast<int>(res[1]);
  s.fov_x_deg = fov[0];
  s.fov_y_deg = fov[1];
  return s;
}
}  // namespace

nlohmann::json to_json(const ProblemSpec& s) {
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : s.stack.layers) {
    nlohmann::json j = sampling_json(l.sampling);
    j["depth_d"] = l.depth_d;
    layers.push_back(j);
  }
  nlohmann::json gazes = nlohmann::json::array();
  for (const auto& g : s.gazes) gazes.push_back({g.theta_x_deg, g.theta_y_deg});
  nlohmann::json out = {
      {"rig", {{"layers", layers}, {"blend", s.stack.blend == optics::LayerBlend::kAdditive ? "additive" : "attenuating"}}},
      {"eye",
       {{"pupil_radius_m", s.eye.pupil_radius_m}, {"retina_distance_m", s.eye.retina_distance_m},
        {"axis_distance_m", s.eye.axis_distance_m}}},
      {"retina", sampling_json(s.retina)},
      {"gazes_deg", gazes},
      {"focal_depths_d", s.focal_depths_d},
      {"pupil_samples", s.pupil_samples},
      {"weights", to_string(s.weights)},
      {"weight_params",
       {{"fovea_half_angle_deg", s.weight_params.fovea_half_angle_deg}, {"mar0_deg", s.weight_params.mar0_deg},
        {"mar_slope", s.weight_params.mar_slope}, {"min_row_weight", s.weight_params.min_row_weight}}},
  };
  // Only when set: files without per-layer counts stay as they were.
  if (!s.pupil_samples_by_focus_layer.empty()) out["pupil_samples_by_focus_layer"] = s.pupil_samples_by_focus_layer;
  return out;
}

Result<ProblemSpec> problem_from_json(const nlohmann::json& json, const std::string& path) {
  ProblemSpec s;
  JsonFields top(json, "");
  const nlohmann::json& rig = top.object("rig");
  const nlohmann::json& eye = top.object("eye");
  const nlohmann::json& retina = top.object("retina");
  const nlohmann::json& gazes = top.array("gazes_deg");
  std::vector<double> focus = top.numbers("focal_depths_d", {0, 1000});
  s.pupil_samples = top.integer_or("pupil_samples", 11, {1, 64});
  const nlohmann::json by_focus_layer = top.has("pupil_samples_by_focus_layer") ? top.array("pupil_samples_by_focus_layer") : nlohmann::json::array();
  std::string weights = top.string_or("weights", "step");
  const nlohmann::json wp = top.has("weight_params") ? top.object("weight_params") : nlohmann::json::object();
  FRO_RETURN_IF_ERROR(top.finish().with_context(path));
  FRO_ASSIGN_OR_RETURN(s.weights, parse_weight_kind(weights));
  s.focal_depths_d = focus;
  for (size_t a = 0; a < by_focus_layer.size(); ++a) {
    const std::string at = "pupil_samples_by_focus_layer[" + std::to_string(a) + "]";
    if (!by_focus_layer[a].is_array()) return ParseError(path + ": " + at + ": must be an array of per-layer counts");
    std::vector<int> row;
    for (size_t j = 0; j < by_focus_layer[a].size(); ++j) {
      const nlohmann::json& n = by_focus_layer[a][j];
      if (!n.is_number_integer() || n.get<std::int64_t>() < 1 || n.get<std::int64_t>() > 64)
        return ParseError(path + ": " + at + "[" + std::to_string(j) + "]: must be an integer in [1, 64], got " + n.dump());
      row.push_back(n.get<int>());
    }
    s.pupil_samples_by_focus_layer.push_back(std::move(row));
  }
  {
    JsonFields f(rig, "rig");
    const nlohmann::json& layers = f.array("layers");
    std::string blend = f.string_or("blend", "additive");
    FRO_RETURN_IF_ERROR(f.finish().with_context(path));
    if (blend != "additive" && blend != "attenuating") return ParseError(path + ": rig.blend: expected additive|attenuating");
    s.stack.blend = blend == "additive" ? optics::LayerBlend::kAdditive : optics::LayerBlend::kAttenuating;
    s.stack.layers.clear();
    for (size_t i = 0; i < layers.size(); ++i) {
      JsonFields lf(layers[i], "rig.layers[" + std::to_string(i) + "]");
      optics::Layer l;
      l.depth_d = lf.number("depth_d", {0, 1e6});
      l.sampling = read_sampling(lf);
      FRO_RETURN_IF_ERROR(lf.finish().with_context(path));
      s.stack.layers.push_back(l);
    }
  }
  {
    JsonFields f(eye, "eye");
    s.eye.pupil_radius_m = f.number("pupil_radius_m", {0, 1});
    s.eye.retina_distance_m = f.number_or("retina_distance_m", 0.025, {0, 1, true});
    s.eye.axis_distance_m = f.number("axis_distance_m", {0, 1});
    FRO_RETURN_IF_ERROR(f.finish().with_context(path));
  }
  {
    JsonFields f(retina, "retina");
    s.retina = read_sampling(f);
    FRO_RETURN_IF_ERROR(f.finish().with_context(path));
  }
  {
    JsonFields f(wp, "weight_params");
    s.weight_params.fovea_half_angle_deg = f.number_or("fovea_half_angle_deg", 4.0, {0, 90, true});
    s.weight_params.mar0_deg = f.number_or("mar0_deg", 1.0 / 48.0, {0, 10, true});
    s.weight_params.mar_slope = f.number_or("mar_slope", 0.0275, {0, 10});
    s.weight_params.min_row_weight = f.number_or("min_row_weight", 0.0, {0, 1});
    FRO_RETURN_IF_ERROR(f.finish().with_context(path));
  }
  s.gazes.clear();
  for (size_t i = 0; i < gazes.size(); ++i) {
    const auto& g = gazes[i];
    if (!g.is_array() || g.size() != 2 || !g[0].is_number() || !g[1].is_number())
      return ParseError(path + ": gazes_deg[" + std::to_string(i) + "]: must be [theta_x_deg, theta_y_deg]");
    s.gazes.push_back({g[0].get<double>(), g[1].get<double>()});
  }
  FRO_RETURN_IF_ERROR(validate(s).with_context(path));
  return s;
}

}  // namespace fro::solver
