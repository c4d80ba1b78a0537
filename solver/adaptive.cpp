#include "solver/adaptive.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include <opencv2/core.hpp>

#include "solver/targets.h"

namespace fro::solver {
namespace {

struct PlaneProbe {
  const ScenePlane* plane;
  optics::ImageSampling sampling;
};

// Planes front to back (nearest = largest diopter first), with their tangent sampling.
std::vector<PlaneProbe> planes_front_to_back(const Scene& scene, const optics::LayerStack& stack) {
  const auto& rig = stack.layers.front().sampling;
  std::vector<PlaneProbe> out;
  for (const ScenePlane& p : scene.planes) {
    const auto fov = p.fov_deg.value_or(std::make_pair(rig.fov_x_deg, rig.fov_y_deg));
    out.push_back({&p, {p.color.cols, p.color.rows, fov.first, fov.second}});
  }
  std::stable_sort(out.begin(), out.end(), [](const PlaneProbe& a, const PlaneProbe& b) { return a.plane->depth_d > b.plane->depth_d; });
  return out;
}

// One probe direction's front-to-back composite: visible weight per plane, and the content level
// (alpha-weighted brightest channel) reaching the eye.
struct ProbeHit {
  std::vector<double> visible;  // per plane of planes_front_to_back
  double level = 0;
};
ProbeHit probe(const std::vector<PlaneProbe>& planes, double u, double v) {
  ProbeHit h;
  h.visible.assign(planes.size(), 0.0);
  double remaining = 1.0;
  for (size_t i = 0; i < planes.size() && remaining > 0; ++i) {
    const PlaneProbe& pp = planes[i];
    const double c = std::floor(pp.sampling.col_of_u(u) + 0.5), r = std::floor(pp.sampling.row_of_v(v) + 0.5);
    if (c < 0 || r < 0 || c >= pp.sampling.width || r >= pp.sampling.height) continue;
    const int ci = static_cast<int>(c), ri = static_cast<int>(r);
    const double a = pp.plane->alpha.empty() ? 1.0 : pp.plane->alpha.at<float>(ri, ci);
    if (a <= 0) continue;
    const float* px = pp.plane->color.ptr<float>(ri) + static_cast<size_t>(ci) * pp.plane->color.channels();
    double brightest = 0;
    for (int ch = 0; ch < pp.plane->color.channels(); ++ch) brightest = std::max(brightest, static_cast<double>(px[ch]));
    const double vis = remaining * a;
    h.visible[i] += vis;
    h.level += vis * brightest;
    remaining -= vis;
  }
  return h;
}

std::int64_t weighted_row_count(const ProblemSpec& spec) {
  const std::vector<float> w = retinal_weights(spec.retina, spec.weights, spec.weight_params);
  const float floor = static_cast<float>(spec.weight_params.min_row_weight);  // as Solver drops them
  return std::count_if(w.begin(), w.end(), [&](float x) { return x > 0 && x >= floor; });
}

}  // namespace

Status validate(const AdaptiveOptions& o) {
  if (!(o.min_depth_fraction >= 0 && o.min_depth_fraction < 1)) return InvalidArgument("adaptive: min_depth_fraction must lie in [0, 1)");
  if (!(o.samples_per_blur_px > 0 && std::isfinite(o.samples_per_blur_px))) return InvalidArgument("adaptive: samples_per_blur_px must be > 0");
  if (!(o.empty_level >= 0 && o.empty_level < 1)) return InvalidArgument("adaptive: empty_level must lie in [0, 1)");
  if (!(o.empty_margin_deg >= 0 && std::isfinite(o.empty_margin_deg))) return InvalidArgument("adaptive: empty_margin_deg must be >= 0");
  if (o.probe_width < 2 || o.probe_height < 2 || o.probe_width > 4096 || o.probe_height > 4096)
    return InvalidArgument("adaptive: probe_width and probe_height must lie in [2, 4096]");
  if (o.min_pupil_samples < 1 || o.min_pupil_samples > 64)
    return InvalidArgument("adaptive: min_pupil_samples must lie in [1, 64], got " + std::to_string(o.min_pupil_samples));
  if (!(o.max_dropped_weight_share >= 0 && o.max_dropped_weight_share < 1))
    return InvalidArgument("adaptive: max_dropped_weight_share must lie in [0, 1)");
  if (!(o.min_covered_for_scene_choices >= 0 && o.min_covered_for_scene_choices <= 1))
    return InvalidArgument("adaptive: min_covered_for_scene_choices must lie in [0, 1]");
  return Status::Ok();
}

DepthHistogram visible_depth_histogram(const Scene& scene, const optics::LayerStack& stack, const AdaptiveOptions& o) {
  const auto planes = planes_front_to_back(scene, stack);
  const auto& rig = stack.layers.front().sampling;
  const optics::ImageSampling grid{o.probe_width, o.probe_height, rig.fov_x_deg, rig.fov_y_deg};
  std::vector<double> per_plane(planes.size(), 0.0);
  double covered = 0;
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      const ProbeHit h = probe(planes, grid.u_of_col(c), grid.v_of_row(r));
      double any = 0;
      for (size_t i = 0; i < planes.size(); ++i) per_plane[i] += h.visible[i], any += h.visible[i];
      covered += any;
    }
  const double n = static_cast<double>(grid.pixel_count());
  DepthHistogram out;
  // Merge planes of equal depth, ascending.
  std::vector<std::pair<double, double>> bins;
  for (size_t i = 0; i < planes.size(); ++i) bins.push_back({planes[i].plane->depth_d, per_plane[i] / n});
  std::sort(bins.begin(), bins.end());
  for (const auto& [d, f] : bins) {
    if (!out.depth_d.empty() && out.depth_d.back() == d) out.fraction.back() += f;
    else out.depth_d.push_back(d), out.fraction.push_back(f);
  }
  out.covered = covered / n;
  return out;
}

double blur_radius_layer_px(const optics::ViewerModel& eye, const optics::Layer& layer, double focus_d) {
  // Angular radius rho |d - f| (radians, small-angle) over the layer's mean pitch in tangent units.
  const double pitch = layer.sampling.tangent_span_x() / layer.sampling.width;
  return eye.pupil_radius_m * std::abs(layer.depth_d - focus_d) / pitch;
}

int pupil_samples_for_blur(double blur_radius_px, double samples_per_blur_px, int max_samples) {
  const int n = static_cast<int>(std::ceil(samples_per_blur_px * 2.0 * blur_radius_px - 1e-9));
  return std::clamp(n, 1, std::max(1, max_samples));
}

double row_floor_for_weight_share(const std::vector<float>& weights, double max_share, double* dropped_share) {
  std::vector<float> w;
  w.reserve(weights.size());
  double total = 0;
  for (float x : weights)
    if (x > 0) w.push_back(x), total += x;
  std::sort(w.begin(), w.end());
  // Walk up from the lightest row; the floor is the first weight that would push the share over
  // (rows equal to it stay: w >= floor is kept, so ties never push the share over either).
  float floor = 0;
  double sum = 0;
  for (size_t i = 0; i < w.size() && floor == 0; ++i) {
    if (sum + w[i] > max_share * total) floor = i == 0 ? -1.f : w[i];
    sum += w[i];
  }
  if (floor < 0) floor = 0;  // not even the lightest row fits
  double dropped = 0;
  for (size_t i = 0; i < w.size() && w[i] < floor; ++i) dropped += w[i];
  if (dropped_share) *dropped_share = total > 0 ? dropped / total : 0.0;
  return floor;
}

nlohmann::json AdaptivePlan::to_json() const {
  nlohmann::json gz = nlohmann::json::array(), cg = nlohmann::json::array();
  for (const auto& g : gazes) gz.push_back({g.theta_x_deg, g.theta_y_deg});
  for (const auto& g : candidate_gazes) cg.push_back({g.theta_x_deg, g.theta_y_deg});
  return {{"depth_histogram", {{"depth_d", histogram.depth_d}, {"fraction", histogram.fraction}, {"covered", histogram.covered}}},
          {"candidate_focal_d", candidate_focal_d},
          {"focal_content_fraction", focal_content_fraction},
          {"focal_depths_d", focal_depths_d},
          {"samples_needed_per_focus_and_layer", samples_needed},
          {"pupil_samples", pupil_samples},
          {"pupil_samples_by_focus_layer", spec.pupil_samples_by_focus_layer},
          {"candidate_gazes_deg", cg},
          {"gazes_deg", gz},
          {"channels", channels},
          {"skip_empty_tiles", options.skip_empty},
          {"min_row_weight", min_row_weight},
          {"dropped_weight_share", dropped_weight_share},
          {"full_rows", full_rows},
          {"rows", rows},
          {"work_ratio", work_ratio},
          {"limits", limits},
          {"notes", notes}};
}

AdaptiveOptions auto_adaptive_options() {
  AdaptiveOptions o;
  o.select_focal_depths = false;
  o.min_covered_for_scene_choices = 0.5;
  // Below 4 samples per side the solve fits the few sampled rays and loses up to 0.17 dB at a
  // quarter of the panel's size (2 and 3 samples), where the blur rule alone asks for 2.
  o.min_pupil_samples = 4;
  o.pupil_samples_for_exact_model_only = true;
  return o;
}

Result<AdaptivePlan> plan_adaptive(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options,
                                   const AdaptiveOptions& requested) {
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(options));
  FRO_RETURN_IF_ERROR(validate(requested));
  // The planning walks the full problem's rows: refuse one that could never be set up first.
  FRO_RETURN_IF_ERROR(estimate_memory(spec, options, scene.channels()).status());
  AdaptivePlan plan;
  plan.spec = spec;
  plan.options = options;
  plan.channels = scene.channels();
  plan.histogram = visible_depth_histogram(scene, spec.stack, requested);
  AdaptiveOptions o = requested;
  if (plan.histogram.covered < requested.min_covered_for_scene_choices &&
      (requested.select_focal_depths || requested.select_pupil_samples)) {
    o.select_focal_depths = o.select_pupil_samples = false;
    char text[200];
    std::snprintf(text, sizeof text,
                  "the scene covers %.1f %% of the field, under %.0f %%: every focal depth and the full pupil sampling are kept",
                  100.0 * plan.histogram.covered, 100.0 * requested.min_covered_for_scene_choices);
    plan.notes.push_back(text);
  }
  if (o.select_pupil_samples && o.pupil_samples_for_exact_model_only && options.model == ModelKind::kFast) {
    o.select_pupil_samples = false;
    plan.notes.push_back("pupil samples: the fast model keeps the full sampling (its products cost the same at any sampling)");
  }
  plan.candidate_focal_d = resolve_focal_depths(spec, &scene);
  std::vector<double> cand = plan.candidate_focal_d;
  std::sort(cand.begin(), cand.end());
  plan.candidate_focal_d = cand;

  // Focal depths: the histogram's mass in each candidate's cell (half way to its neighbours).
  for (size_t a = 0; a < cand.size(); ++a) {
    const double lo = a == 0 ? -1e9 : 0.5 * (cand[a - 1] + cand[a]);
    const double hi = a + 1 == cand.size() ? 1e9 : 0.5 * (cand[a] + cand[a + 1]);
    double f = 0;
    for (size_t i = 0; i < plan.histogram.depth_d.size(); ++i) {
      const double d = plan.histogram.depth_d[i];
      if (d >= lo && (d < hi || (a + 1 == cand.size() && d <= hi))) f += plan.histogram.fraction[i];
    }
    plan.focal_content_fraction.push_back(plan.histogram.covered > 0 ? f / plan.histogram.covered : 0.0);
  }
  for (size_t a = 0; a < cand.size(); ++a)
    if (!o.select_focal_depths || plan.focal_content_fraction[a] >= o.min_depth_fraction) plan.focal_depths_d.push_back(cand[a]);
  if (plan.focal_depths_d.empty()) {  // an empty scene: keep the candidate with the most content (or the middle)
    const auto it = std::max_element(plan.focal_content_fraction.begin(), plan.focal_content_fraction.end());
    plan.focal_depths_d.push_back(cand[static_cast<size_t>(it - plan.focal_content_fraction.begin())]);
  }
  plan.spec.focal_depths_d = plan.focal_depths_d;

  // Pupil samples from the blur radius, per kept focus and layer, at most the full problem's count
  // there (its pupil_samples_by_focus_layer row for that depth, or pupil_samples).
  auto full_row = [&](double f) {
    for (size_t a = 0; a < spec.focal_depths_d.size(); ++a)
      if (spec.focal_depths_d[a] == f) return layer_pupil_samples(spec, a);
    return layer_pupil_samples(spec, spec.focal_depths_d.size());  // an auto focal set: pupil_samples everywhere
  };
  int needed_max = 1;
  double max_blur_rad = 0;
  std::vector<std::vector<int>> full_rows;
  for (double f : plan.focal_depths_d) {
    std::vector<int> row;
    full_rows.push_back(full_row(f));
    for (size_t j = 0; j < spec.stack.layers.size(); ++j) {
      const optics::Layer& layer = spec.stack.layers[j];
      const int full = full_rows.back()[j];
      const int n = std::min(std::max(o.min_pupil_samples,
                                      pupil_samples_for_blur(blur_radius_layer_px(spec.eye, layer, f), o.samples_per_blur_px, full)),
                             full);
      row.push_back(n);
      needed_max = std::max(needed_max, n);
      max_blur_rad = std::max(max_blur_rad, spec.eye.pupil_radius_m * std::abs(layer.depth_d - f));
    }
    plan.samples_needed.push_back(row);
  }
  // The derived problem takes each kept focus's row (pupil_samples: the largest, which bounds them
  // and which the exact targets use); without the choice, the full problem's rows of the kept depths.
  const std::vector<std::vector<int>>& used = o.select_pupil_samples ? plan.samples_needed : full_rows;
  plan.pupil_samples = 1;
  bool rows_differ = false;
  for (const auto& row : used)
    for (int n : row) plan.pupil_samples = std::max(plan.pupil_samples, n), rows_differ = rows_differ || n != used.front().front();
  if (!o.select_pupil_samples) plan.pupil_samples = spec.pupil_samples;
  plan.spec.pupil_samples = plan.pupil_samples;
  plan.spec.pupil_samples_by_focus_layer.clear();
  if (rows_differ || !spec.pupil_samples_by_focus_layer.empty()) plan.spec.pupil_samples_by_focus_layer = used;

  // Empty views: with step weights, a gaze whose fovea sees nothing is skipped.
  plan.candidate_gazes = spec.gazes;
  const bool step = spec.weights == WeightKind::kStep && options.method == Method::kFro;
  if (o.skip_empty_views && step) {
    const auto planes = planes_front_to_back(scene, spec.stack);
    const auto& rig = spec.stack.layers.front().sampling;
    const optics::ImageSampling grid{o.probe_width, o.probe_height, rig.fov_x_deg, rig.fov_y_deg};
    const double reach = spec.weight_params.fovea_half_angle_deg + o.empty_margin_deg + optics::rad_to_deg(max_blur_rad);
    std::vector<Eigen::Vector3d> content;
    for (int r = 0; r < grid.height; ++r)
      for (int c = 0; c < grid.width; ++c) {
        const double u = grid.u_of_col(c), v = grid.v_of_row(r);
        if (probe(planes, u, v).level > o.empty_level) content.push_back(Eigen::Vector3d(u, v, 1.0).normalized());
      }
    for (const optics::Gaze& g : spec.gazes) {
      const Eigen::Vector3d axis = optics::gaze_rotation(g).col(2);
      const double cos_reach = std::cos(optics::deg_to_rad(reach));
      const bool sees = std::any_of(content.begin(), content.end(), [&](const Eigen::Vector3d& d) { return d.dot(axis) >= cos_reach; });
      if (sees) plan.gazes.push_back(g);
    }
    if (plan.gazes.empty()) plan.gazes.push_back(spec.gazes[spec.gazes.size() / 2]);
  } else {
    plan.gazes = spec.gazes;
  }
  plan.spec.gazes = plan.gazes;
  // Empty tiles inside a view: a block of the lit rows, where the solve can take one.
  plan.options.skip_empty = o.skip_empty_tiles;
  if (plan.histogram.covered < 0.999 && o.skip_empty_tiles && (options.model != ModelKind::kFast || options.solver != SolverKind::kSart))
    plan.limits.push_back("empty tiles: only whole views whose fovea is empty are skipped; skipping empty tiles inside a view needs "
                          "block products (ForwardModel::make_block), which only the fast model has, and SART");
  // Rows: with acuity weights, the lightest rows leave the solve while they carry little of the weight.
  plan.min_row_weight = spec.weight_params.min_row_weight;
  if (spec.weights == WeightKind::kAcuity) {
    const std::vector<float> w = retinal_weights(spec.retina, spec.weights, spec.weight_params);
    if (spec.weight_params.min_row_weight > 0) {
      plan.notes.push_back("rows: the problem sets its own min_row_weight, kept");
      double total = 0, under = 0;
      for (float x : w) total += x, under += x < spec.weight_params.min_row_weight ? x : 0.f;
      plan.dropped_weight_share = total > 0 ? under / total : 0.0;
    } else if (o.select_row_floor && o.max_dropped_weight_share > 0) {
      plan.min_row_weight = row_floor_for_weight_share(w, o.max_dropped_weight_share, &plan.dropped_weight_share);
      plan.spec.weight_params.min_row_weight = plan.min_row_weight;
    } else {
      plan.limits.push_back("rows: acuity weights keep every row (no row floor chosen: AdaptiveOptions::max_dropped_weight_share is 0)");
    }
  }

  plan.full_rows = weighted_row_count(spec) * static_cast<std::int64_t>(plan.candidate_focal_d.size() * spec.gazes.size());
  plan.rows = weighted_row_count(plan.spec) * static_cast<std::int64_t>(plan.focal_depths_d.size() * plan.gazes.size());
  // Samples summed over the layers, averaged over the focal depths: what a row costs the exact model.
  auto mean_layer_samples = [&](const ProblemSpec& p, size_t focal_count) {
    double total = 0;
    for (size_t a = 0; a < focal_count; ++a)
      for (int n : layer_pupil_samples(p, a)) total += static_cast<double>(optics::pupil_samples(p.eye.pupil_radius_m, n).size());
    return focal_count > 0 ? total / static_cast<double>(focal_count) : 0.0;
  };
  const double full_samples = mean_layer_samples(spec, plan.candidate_focal_d.size());
  const double samples = mean_layer_samples(plan.spec, plan.focal_depths_d.size());
  plan.work_ratio = plan.full_rows > 0 && full_samples > 0
                        ? (static_cast<double>(plan.rows) * samples) / (static_cast<double>(plan.full_rows) * full_samples)
                        : 1.0;
  return plan;
}

Result<SolveResult> solve_adaptive(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options,
                                   const AdaptiveOptions& adaptive, AdaptivePlan* plan_out) {
  FRO_ASSIGN_OR_RETURN(AdaptivePlan plan, plan_adaptive(scene, spec, options, adaptive));
  FRO_ASSIGN_OR_RETURN(SolveResult r, solve(scene, plan.spec, plan.options));
  if (plan_out) *plan_out = std::move(plan);
  return r;
}

double scene_changed_fraction(const Scene& a, const Scene& b) {
  if (a.planes.size() != b.planes.size()) return 1.0;
  double worst = 0;
  for (size_t i = 0; i < a.planes.size(); ++i) {
    const ScenePlane& p = a.planes[i];
    const ScenePlane& q = b.planes[i];
    if (p.depth_d != q.depth_d || p.fov_deg != q.fov_deg || p.color.size() != q.color.size() || p.color.type() != q.color.type() ||
        p.alpha.empty() != q.alpha.empty())
      return 1.0;
    const int ch = p.color.channels();
    std::int64_t count = 0;
    for (int r = 0; r < p.color.rows; ++r) {
      const float* pc = p.color.ptr<float>(r);
      const float* qc = q.color.ptr<float>(r);
      const float* pa = p.alpha.empty() ? nullptr : p.alpha.ptr<float>(r);
      const float* qa = q.alpha.empty() ? nullptr : q.alpha.ptr<float>(r);
      for (int c = 0; c < p.color.cols; ++c) {
        bool differs = pa && pa[c] != qa[c];
        for (int k = 0; k < ch && !differs; ++k) differs = pc[c * ch + k] != qc[c * ch + k];
        count += differs ? 1 : 0;
      }
    }
    worst = std::max(worst, static_cast<double>(count) / static_cast<double>(p.color.total()));
  }
  return worst;
}

Result<std::unique_ptr<AdaptiveStream>> AdaptiveStream::create(const ProblemSpec& spec, const SolveOptions& options) {
  FRO_ASSIGN_OR_RETURN(auto solver, Solver::create(spec, options));
  std::unique_ptr<AdaptiveStream> s(new AdaptiveStream());
  s->track_targets_ = options.targets == TargetKind::kFast && options.method != Method::kBlend && solver->model();
  s->solver_ = std::move(solver);
  return s;
}

Result<AdaptiveStream::Frame> AdaptiveStream::next(const Scene& scene) {
  Frame f;
  if (previous_scene_) {
    f.changed_fraction = scene_changed_fraction(*previous_scene_, scene);
    if (f.changed_fraction == 0) {
      f.layers = previous_layers_;
      f.reused = true;
      return f;
    }
  }
  if (track_targets_) {
    // Rendered by the solver's own renderer, which the solve below then uses as they are.
    FRO_ASSIGN_OR_RETURN(f.targets, solver_->render_targets(scene));
    f.targets_tracked = true;
    if (!f.targets.full && f.targets.rows_rendered == 0 && !previous_layers_.empty()) {
      // The change lies where no view's kept rows look: the problem is the previous one.
      f.layers = previous_layers_;
      f.reused = true;
      previous_scene_ = scene;
      return f;
    }
  }
  Result<SolveResult> solved = solver_->solve(scene, previous_layers_.empty() ? nullptr : &previous_layers_, track_targets_);
  if (!solved.ok()) {
    if (track_targets_) solver_->reset_targets();  // its base frame would no longer be the one previous_layers_ solve
    return solved.status();
  }
  SolveResult r = std::move(solved).value();
  previous_layers_ = r.layers;
  previous_scene_ = scene;
  f.layers = std::move(r.layers);
  f.summary = std::move(r.summary);
  return f;
}

}  // namespace fro::solver
