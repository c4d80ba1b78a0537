#include "solver/solve.h"

#include <omp.h>

#ifdef __AVX2__
#include <immintrin.h>
#endif

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <numeric>
#include <utility>

#include <opencv2/imgproc.hpp>

#include "solver/ray_geometry.h"
#include "solver/fast_target_renderer.h"
#include "solver/sart_kernels.h"
#include "solver/targets.h"

namespace fro::solver {

namespace {
double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

std::string to_string(Method m) {
  switch (m) {
    case Method::kFro: return "fro";
    case Method::kRo: return "ro";
    case Method::kLfs: return "lfs";
    case Method::kBlend: return "blend";
  }
  return "?";
}
Result<Method> parse_method(const std::string& t) {
  if (t == "fro") return Method::kFro;
  if (t == "ro") return Method::kRo;
  if (t == "lfs") return Method::kLfs;
  if (t == "blend") return Method::kBlend;
  return InvalidArgument("method: expected fro|ro|lfs|blend, got '" + t + "'");
}
std::string to_string(SolverKind s) { return s == SolverKind::kSart ? "sart" : "fista"; }
Result<SolverKind> parse_solver_kind(const std::string& t) {
  if (t == "sart") return SolverKind::kSart;
  if (t == "fista") return SolverKind::kFista;
  return InvalidArgument("solver: expected sart|fista, got '" + t + "'");
}
std::string to_string(TargetKind t) { return t == TargetKind::kFast ? "fast" : "exact"; }
Result<TargetKind> parse_target_kind(const std::string& t) {
  if (t == "exact") return TargetKind::kExact;
  if (t == "fast") return TargetKind::kFast;
  return InvalidArgument("targets: expected exact|fast, got '" + t + "'");
}
std::string to_string(StartKind s) {
  switch (s) {
    case StartKind::kAuto: return "auto";
    case StartKind::kZero: return "zero";
    case StartKind::kHalf: return "half";
    case StartKind::kBlend: return "blend";
    case StartKind::kWarm: return "warm";
  }
  return "?";
}
Result<StartKind> parse_start_kind(const std::string& t) {
  if (t == "auto") return StartKind::kAuto;
  if (t == "zero") return StartKind::kZero;
  if (t == "half") return StartKind::kHalf;
  if (t == "blend") return StartKind::kBlend;
  if (t == "warm") return StartKind::kWarm;
  return InvalidArgument("start: expected auto|zero|half|blend|warm, got '" + t + "'");
}
std::string to_string(Termination t) {
  switch (t) {
    case Termination::kIterationLimit: return "iteration_limit";
    case Termination::kConverged: return "converged";
    case Termination::kCancelled: return "cancelled";
    case Termination::kClosedForm: return "closed_form";
  }
  return "?";
}

Status validate(const SolveOptions& o) {
  if (o.iterations < 0 || o.iterations > 100000)
    return InvalidArgument("iterations: must be in [0, 100000], got " + std::to_string(o.iterations));
  if (!(o.relaxation > 0 && o.relaxation < 2))
    return InvalidArgument("relaxation: SART's lambda must be in (0, 2), got " + std::to_string(o.relaxation));
  if (!(std::isfinite(o.prior_weight) && o.prior_weight >= 0))
    return InvalidArgument("prior_weight: must be finite and >= 0, got " + std::to_string(o.prior_weight));
  if (o.solver == SolverKind::kFista && o.relaxation > 1)
    return InvalidArgument("relaxation: FISTA's step must be in (0, 1] (the SART-preconditioned Lipschitz bound), got " +
                           std::to_string(o.relaxation));
  if (!(o.tolerance >= 0 && o.tolerance < 1)) return InvalidArgument("tolerance: must be in [0, 1), got " + std::to_string(o.tolerance));
  if (o.start == StartKind::kWarm && o.warm_start.empty())
    return InvalidArgument("start: warm needs warm_start layers (a previous solution)");
  if (o.lfs_views_per_side < 1 || o.lfs_views_per_side > 32)
    return InvalidArgument("lfs_views_per_side: must be in [1, 32], got " + std::to_string(o.lfs_views_per_side));
  if (!(o.eyebox_m >= 0 && o.eyebox_m < 0.1)) return InvalidArgument("eyebox_m: must be in [0, 0.1) m, got " + std::to_string(o.eyebox_m));
  if (o.settle_frames < 1 || o.settle_frames > 64)
    return InvalidArgument("settle_frames: must be in [1, 64] (frames a changed row stays in the block), got " + std::to_string(o.settle_frames));
  if (!(o.refresh_share >= 0 && o.refresh_share <= 1))
    return InvalidArgument("refresh_share: must be in [0, 1] (the share of each view's rows a block frame refreshes), got " +
                           std::to_string(o.refresh_share));
  if (o.threads < 0 || o.threads > 1024) return InvalidArgument("threads: must be in [0, 1024], got " + std::to_string(o.threads));
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// Linear depth-weighted blending.

namespace {

// Weight of each layer for content at depth d: split between the two distinct layer depths that
// bracket d, in proportion to dioptric distance; the nearest depth alone outside the range; layers
// at one depth share equally.
std::vector<double> blend_weights(const optics::LayerStack& stack, double d) {
  std::vector<double> depths;
  for (const auto& l : stack.layers) depths.push_back(l.depth_d);
  std::vector<double> distinct = depths;
  std::sort(distinct.begin(), distinct.end());
  distinct.erase(std::unique(distinct.begin(), distinct.end()), distinct.end());
  std::vector<double> wd(distinct.size(), 0.0);
  if (distinct.size() == 1 || d <= distinct.front()) {
    wd.front() = 1;
  } else if (d >= distinct.back()) {
    wd.back() = 1;
  } else {
    size_t k = 0;
    while (!(d >= distinct[k] && d <= distinct[k + 1])) ++k;
    const double t = (d - distinct[k]) / (distinct[k + 1] - distinct[k]);
    wd[k] = 1 - t;
    wd[k + 1] = t;
  }
  std::vector<double> w(depths.size(), 0.0);
  for (size_t i = 0; i < distinct.size(); ++i) {
    const auto n = std::count(depths.begin(), depths.end(), distinct[i]);
    for (size_t j = 0; j < depths.size(); ++j)
      if (depths[j] == distinct[i]) w[j] = wd[i] / static_cast<double>(n);
  }
  return w;
}

}  // namespace

namespace {

// Channel ch of a C-channel interleaved image at a bilinear tap: sample_bilinear's arithmetic.
inline float sample_interleaved(const float* img, int C, int ch, const detail::BilinearTap& t) {
  const float* p = img + static_cast<std::ptrdiff_t>(t.index) * C + ch;
  const std::ptrdiff_t sx = static_cast<std::ptrdiff_t>(t.step_x) * C, sy = static_cast<std::ptrdiff_t>(t.step_y) * C;
  const float top = p[0] + t.fx * (p[sx] - p[0]);
  const float bot = p[sy] + t.fx * (p[sy + sx] - p[sy]);
  return top + t.fy * (bot - top);
}

// The map from layer pixels to a plane's pixels that the blend looks along: the pinhole at the
// resting pupil centre, looking along +z. One for the blend and for update_linear_blend's boxes.
detail::PlaneMap blend_plane_map(const optics::ImageSampling& layer, double depth_d, const optics::ImageSampling& plane) {
  View origin;
  return detail::make_plane_map(origin, origin.samples.front(), layer, depth_d, plane);
}

// Linear blending of layer j at the given pixels of its sampling, written into `out` (the layer's
// image, CV_32FC<channels>). Each pixel's value depends on that pixel's ray alone. The planes are
// sampled where they are (no per-call copy of a plane: a stream's update blends a few thousand
// pixels of 700 x 350 planes).
void blend_layer_pixels(const Scene& scene, int channels, const optics::LayerStack& stack, size_t j, const std::vector<std::int32_t>& pixels,
                        cv::Mat& out) {
  const auto fov = detail::rig_fov(stack);
  const auto& ls = stack.layers[j].sampling;
  // Front to back, as the target renderer orders them.
  std::vector<size_t> order(scene.planes.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scene.planes[a].depth_d > scene.planes[b].depth_d; });
  const size_t n = pixels.size();
  std::vector<float> acc(n * channels, 0.f), transmit(n, 1.f);
  for (size_t pi : order) {
    const ScenePlane& p = scene.planes[pi];
    // The colour as the blend reads it: a colour plane's mean in a grey scene (the renderer's mean).
    cv::Mat colour = p.color;
    if (channels == 1 && colour.channels() == 3) {
      std::vector<cv::Mat> ch;
      cv::split(colour, ch);
      colour = (ch[0] + ch[1] + ch[2]) / 3.0;
    }
    if (!colour.isContinuous()) colour = colour.clone();
    cv::Mat alpha = p.alpha.empty() || p.alpha.isContinuous() ? p.alpha : p.alpha.clone();
    const int C = colour.channels();
    const float* col = colour.ptr<float>();
    const float* alp = alpha.empty() ? nullptr : alpha.ptr<float>();
    const auto pfov = p.fov_deg.value_or(fov);
    const optics::ImageSampling plane{p.color.cols, p.color.rows, pfov.first, pfov.second};
    const detail::PlaneMap pm = blend_plane_map(ls, p.depth_d, plane);
    const float wj = static_cast<float>(blend_weights(stack, p.depth_d)[j]);
#pragma omp parallel for schedule(static) if (n > 8192)
    for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) {
      double c, r;
      if (!pm.map(pixels[i] % ls.width, pixels[i] / ls.width, &c, &r)) continue;
      const detail::BilinearTap t = detail::bilinear_tap(c, r, plane.width, plane.height);
      if (t.index < 0) continue;  // outside the plane: no colour, no alpha
      // Its alpha, and its colour inside the extent (at most 1, as the renderer clamps them).
      const float a = std::min(1.f, alp ? detail::sample_bilinear(alp, t) : 1.f);
      for (int ch = 0; ch < channels; ++ch) {
        const float v = std::min(1.f, sample_interleaved(col, C, C == 1 ? 0 : ch, t));
        acc[ch * n + i] += wj * transmit[i] * a * v;
      }
      transmit[i] *= 1.f - a;
    }
  }
  float* o = out.ptr<float>();
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < channels; ++c) o[static_cast<size_t>(pixels[i]) * channels + c] = std::clamp(acc[c * n + i], 0.f, 1.f);
}

// The bounding box [c0, c1] x [r0, r1] of the pixels where two same-sized images differ; false
// when they do not.
bool changed_box(const cv::Mat& a, const cv::Mat& b, int* c0, int* c1, int* r0, int* r1) {
  cv::Mat diff;
  cv::absdiff(a, b, diff);
  cv::Mat any = diff.reshape(1, diff.rows) != 0;  // rows x (cols * channels)
  std::vector<cv::Point> at;
  cv::findNonZero(any, at);
  if (at.empty()) return false;
  const int C = a.channels();
  *c0 = a.cols, *c1 = -1, *r0 = a.rows, *r1 = -1;
  for (const cv::Point& p : at) {
    *c0 = std::min(*c0, p.x / C), *c1 = std::max(*c1, p.x / C);
    *r0 = std::min(*r0, p.y), *r1 = std::max(*r1, p.y);
  }
  return true;
}

}  // namespace

Result<std::vector<cv::Mat>> linear_blend(const Scene& scene, const optics::LayerStack& stack) {
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(optics::validate(stack));
  const int channels = scene.channels();  // (not free: a grey test over every plane)
  std::vector<cv::Mat> layers;
  for (size_t j = 0; j < stack.layers.size(); ++j) {
    const auto& ls = stack.layers[j].sampling;
    cv::Mat out(ls.height, ls.width, CV_MAKETYPE(CV_32F, channels), cv::Scalar::all(0));
    blend_layer_pixels(scene, channels, stack, j, detail::all_pixels(ls), out);
    layers.push_back(out);
  }
  return layers;
}

Result<std::vector<cv::Mat>> update_linear_blend(const Scene& previous_scene, const std::vector<cv::Mat>& previous_blend, const Scene& scene,
                                                 const optics::LayerStack& stack) {
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(optics::validate(stack));
  const int channels = scene.channels();
  // (The previous blend's type says the previous scene's channel count.)
  bool same_structure = previous_blend.size() == stack.layers.size() && previous_scene.planes.size() == scene.planes.size();
  for (size_t j = 0; same_structure && j < previous_blend.size(); ++j) {
    const auto& ls = stack.layers[j].sampling;
    same_structure = previous_blend[j].rows == ls.height && previous_blend[j].cols == ls.width &&
                     previous_blend[j].type() == CV_MAKETYPE(CV_32F, channels);
  }
  for (size_t k = 0; same_structure && k < scene.planes.size(); ++k) {
    const ScenePlane &a = previous_scene.planes[k], &b = scene.planes[k];
    same_structure = a.depth_d == b.depth_d && a.fov_deg == b.fov_deg && a.color.size() == b.color.size() && a.color.type() == b.color.type() &&
                     a.alpha.empty() == b.alpha.empty();
  }
  if (!same_structure) return linear_blend(scene, stack);  // nothing to carry over
  // Per layer, the box of layer pixels whose pinhole ray meets a changed scene pixel (or its
  // bilinear neighbour) on some plane: each plane's changed box, grown by one pixel, mapped back
  // through the inverse of the layer-to-plane homography (its corners bound the image of a box).
  const auto fov = detail::rig_fov(stack);
  std::vector<cv::Rect> boxes(stack.layers.size());
  for (size_t k = 0; k < scene.planes.size(); ++k) {
    const ScenePlane &a = previous_scene.planes[k], &b = scene.planes[k];
    int c0, c1, r0, r1;
    bool changed = changed_box(a.color, b.color, &c0, &c1, &r0, &r1);
    if (!a.alpha.empty()) {
      int ac0, ac1, ar0, ar1;
      if (changed_box(a.alpha, b.alpha, &ac0, &ac1, &ar0, &ar1)) {
        if (!changed) c0 = ac0, c1 = ac1, r0 = ar0, r1 = ar1;
        else c0 = std::min(c0, ac0), c1 = std::max(c1, ac1), r0 = std::min(r0, ar0), r1 = std::max(r1, ar1);
        changed = true;
      }
    }
    if (!changed) continue;
    const auto pfov = b.fov_deg.value_or(fov);
    const optics::ImageSampling plane{b.color.cols, b.color.rows, pfov.first, pfov.second};
    for (size_t j = 0; j < stack.layers.size(); ++j) {
      const auto& ls = stack.layers[j].sampling;
      const detail::PlaneMap pm = blend_plane_map(ls, b.depth_d, plane);
      const cv::Matx33d H(pm.a[0], pm.a[1], pm.a[2], pm.b[0], pm.b[1], pm.b[2], pm.c[0], pm.c[1], pm.c[2]);
      const cv::Matx33d inv = H.inv();
      double lc0 = 1e300, lc1 = -1e300, lr0 = 1e300, lr1 = -1e300;
      bool bounded = pm.in_front;
      for (double pc : {c0 - 1.0, c1 + 1.0})
        for (double pr : {r0 - 1.0, r1 + 1.0}) {
          const cv::Vec3d h = inv * cv::Vec3d(pc, pr, 1.0);
          if (!(h[2] > 0)) bounded = false;
          lc0 = std::min(lc0, h[0] / h[2]), lc1 = std::max(lc1, h[0] / h[2]);
          lr0 = std::min(lr0, h[1] / h[2]), lr1 = std::max(lr1, h[1] / h[2]);
        }
      cv::Rect box = cv::Rect(0, 0, ls.width, ls.height);  // unbounded: the whole layer
      if (bounded && std::isfinite(lc0) && std::isfinite(lc1) && std::isfinite(lr0) && std::isfinite(lr1)) {
        const int x0 = static_cast<int>(std::floor(std::max(lc0, -2.0))) - 1, x1 = static_cast<int>(std::ceil(std::min(lc1, ls.width + 1.0))) + 1;
        const int y0 = static_cast<int>(std::floor(std::max(lr0, -2.0))) - 1, y1 = static_cast<int>(std::ceil(std::min(lr1, ls.height + 1.0))) + 1;
        box = cv::Rect(x0, y0, x1 - x0 + 1, y1 - y0 + 1) & cv::Rect(0, 0, ls.width, ls.height);
      }
      boxes[j] = boxes[j].area() == 0 ? box : (boxes[j] | box);
    }
  }
  std::vector<cv::Mat> layers;
  for (size_t j = 0; j < stack.layers.size(); ++j) {
    cv::Mat out = previous_blend[j].clone();
    const cv::Rect& box = boxes[j];
    if (box.area() > 0) {
      std::vector<std::int32_t> pixels;
      pixels.reserve(static_cast<size_t>(box.area()));
      for (int r = box.y; r < box.y + box.height; ++r)
        for (int c = box.x; c < box.x + box.width; ++c) pixels.push_back(r * out.cols + c);
      blend_layer_pixels(scene, channels, stack, j, pixels, out);
    }
    layers.push_back(std::move(out));
  }
  return layers;
}

Result<std::vector<cv::Mat>> patched_warm_start(const std::vector<cv::Mat>& previous_layers, const std::vector<cv::Mat>& previous_blend,
                                                const std::vector<cv::Mat>& blend, int margin_px, double* patched_fraction) {
  if (margin_px < 0 || margin_px > 64) return InvalidArgument("patched_warm_start: margin_px must be in [0, 64], got " + std::to_string(margin_px));
  if (previous_layers.empty() || previous_layers.size() != previous_blend.size() || previous_layers.size() != blend.size())
    return InvalidArgument("patched_warm_start: needs as many previous layers, previous blends and blends, at least one");
  std::vector<cv::Mat> start;
  double patched = 0, total = 0;
  for (size_t j = 0; j < blend.size(); ++j) {
    const cv::Mat &prev = previous_layers[j], &b0 = previous_blend[j], &b1 = blend[j];
    if (prev.empty() || prev.size() != b1.size() || b0.size() != b1.size() || prev.type() != b1.type() || b0.type() != b1.type() ||
        b1.depth() != CV_32F)
      return InvalidArgument("patched_warm_start: layer " + std::to_string(j) + ": the layers and blends differ in size or type");
    cv::Mat diff;
    cv::absdiff(b0, b1, diff);
    if (diff.channels() > 1) {  // the largest change over the channels, per pixel
      cv::Mat largest;
      cv::reduce(diff.reshape(1, static_cast<int>(diff.total())), largest, 1, cv::REDUCE_MAX);
      diff = largest.reshape(1, b1.rows);
    }
    cv::Mat differs = diff > 0;  // 255 where the blend changed
    if (margin_px > 0)
      cv::dilate(differs, differs, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * margin_px + 1, 2 * margin_px + 1)));
    cv::Mat out = prev.clone();
    b1.copyTo(out, differs);
    patched += cv::countNonZero(differs);
    total += static_cast<double>(differs.total());
    start.push_back(std::move(out));
  }
  if (patched_fraction) *patched_fraction = total > 0 ? patched / total : 0;
  return start;
}

// ---------------------------------------------------------------------------------------------
// Views, weights and the memory estimate.

namespace {

struct ProblemViews {
  std::vector<View> views;
  std::vector<std::int32_t> kept_rows;  // empty: all
  std::vector<float> row_weights;       // per kept row (the same for every view)
};

ProblemViews build_views(const ProblemSpec& spec, const SolveOptions& o, const std::vector<double>& focal) {
  ProblemViews pv;
  if (o.method == Method::kLfs) {
    const int n = o.lfs_views_per_side;
    for (int iy = 0; iy < n; ++iy)
      for (int ix = 0; ix < n; ++ix) {
        View v;
        const double sx = n == 1 ? 0.0 : (ix / (n - 1.0) - 0.5) * o.eyebox_m;
        const double sy = n == 1 ? 0.0 : (0.5 - iy / (n - 1.0)) * o.eyebox_m;
        v.pupil = optics::Vec3(sx, sy, 0);
        pv.views.push_back(v);
      }
    pv.row_weights.assign(static_cast<size_t>(spec.retina.pixel_count()), 1.f);
    return pv;
  }
  std::vector<optics::Gaze> gazes = spec.gazes;
  if (o.method == Method::kRo) gazes = {{0, 0}};
  for (size_t a = 0; a < focal.size(); ++a)
    for (const auto& g : gazes) pv.views.push_back(eye_view(spec.eye, g, focal[a], layer_pupil_samples(spec, a)));
  const std::vector<float> w = retinal_weights(spec.retina, spec.weights, spec.weight_params);
  // Rows of weight zero (step) or under the floor (min_row_weight, for acuity weights) leave the problem.
  const float floor = static_cast<float>(spec.weight_params.min_row_weight);
  if (spec.weights == WeightKind::kStep || floor > 0) {
    for (size_t i = 0; i < w.size(); ++i)
      if (w[i] > 0 && w[i] >= floor) pv.kept_rows.push_back(static_cast<std::int32_t>(i)), pv.row_weights.push_back(w[i]);
  } else {
    pv.row_weights = w;
  }
  return pv;
}

// Rows per view before building anything: the disk of kept rows (the step fovea, or where acuity
// weights reach min_row_weight) counted analytically.
double estimated_rows_per_view(const ProblemSpec& spec, const SolveOptions& o) {
  const double all = static_cast<double>(spec.retina.pixel_count());
  if (o.method == Method::kLfs) return all;
  const WeightParams& p = spec.weight_params;
  double kept_half_angle_deg = p.fovea_half_angle_deg;
  if (spec.weights == WeightKind::kAcuity && p.min_row_weight > 0 && p.mar_slope > 0) {
    // w(e) = (omega_0 / (omega_0 + m e))^2 >= floor  <=>  e <= omega_0 (1 / sqrt(floor) - 1) / m
    kept_half_angle_deg = std::min(89.0, p.mar0_deg * (1 / std::sqrt(p.min_row_weight) - 1) / p.mar_slope);
  } else if (spec.weights != WeightKind::kStep) {
    return all;
  }
  const double t = std::tan(optics::deg_to_rad(kept_half_angle_deg));
  const double ku = spec.retina.tangent_span_x() / spec.retina.width, kv = spec.retina.tangent_span_y() / spec.retina.height;
  return std::min(all, optics::kPi * t * t / (ku * kv) + 4 * t / std::min(ku, kv) + 4);
}

double view_count(const ProblemSpec& spec, const SolveOptions& o, size_t focal) {
  if (o.method == Method::kLfs) return static_cast<double>(o.lfs_views_per_side) * o.lfs_views_per_side;
  if (o.method == Method::kBlend) return 0;
  return static_cast<double>(focal) * (o.method == Method::kRo ? 1.0 : static_cast<double>(spec.gazes.size()));
}

std::string mib(double b) { return std::to_string(static_cast<long long>(b / (1 << 20))) + " MiB"; }

}  // namespace

Result<MemoryEstimate> estimate_memory(const ProblemSpec& spec, const SolveOptions& o, int channels) {
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(o));
  const size_t focal = spec.focal_depths_d.empty() ? static_cast<size_t>(spec.auto_focal_count) : spec.focal_depths_d.size();
  const double views = view_count(spec, o, focal);
  const double rows = estimated_rows_per_view(spec, o) * views;
  double cols = 0, samples = 0;
  for (const auto& l : spec.stack.layers) cols += static_cast<double>(l.sampling.pixel_count());
  samples = o.method == Method::kLfs ? 1 : static_cast<double>(spec.pupil_samples) * spec.pupil_samples;
  MemoryEstimate m;
  m.targets_bytes = static_cast<std::uint64_t>(rows * channels * 4);
  // Per channel the product, the scaled residual and the interleaved copy of the targets, row
  // scales, row weights, kept rows; layers, the layers of the kept product, gradient, column sums,
  // previous and extrapolated iterates per channel; one retina-sized image per render.
  m.work_bytes = static_cast<std::uint64_t>(rows * 4 * (3 * channels + 2) + estimated_rows_per_view(spec, o) * 8 + cols * 4 * (7 * channels + 8) +
                                            static_cast<double>(spec.retina.pixel_count()) * 4 * 4);
  if (o.method != Method::kBlend) {
    if (o.model == ModelKind::kFast) {
      m.model_bytes = static_cast<std::uint64_t>(rows * spec.stack.layers.size() * 20 + cols * 4 * 2 * (focal + 2));
    } else {
      m.model_bytes = static_cast<std::uint64_t>(views * samples * spec.stack.layers.size() * 80 + cols * 4 * 4);
    }
  }
  const std::uint64_t budget = effective_memory_budget(spec);
  if (static_cast<double>(m.total()) > static_cast<double>(budget))
    return ResourceExhausted("problem needs about " + mib(static_cast<double>(m.total())) + " (targets " +
                             mib(static_cast<double>(m.targets_bytes)) + ", model " + mib(static_cast<double>(m.model_bytes)) +
                             ", work " + mib(static_cast<double>(m.work_bytes)) + "), over the memory budget of " +
                             mib(static_cast<double>(budget)) + "; reduce the retina, layers, views or pupil samples");
  return m;
}

// ---------------------------------------------------------------------------------------------
// The solver.

namespace {
// The iterations' buffers, kept from solve to solve: a realtime stream solves every frame on the
// same problem, and fresh vectors of rows x channels floats cost their page faults every frame.
struct IterationBuffers {
  std::vector<float> x, targets, res, grad, x0, prev, extr;
  // P x of the layers the last solve ended on: a stream warm-started from them begins with that
  // product instead of computing it again (one apply of the six a 5-iteration realtime frame
  // makes). product_channels is C while `product` is P x for x as it stands (C channels), else 0;
  // writing a start into x keeps it only when the start equals x value for value (float ==), so
  // the result is the same as without it. (No copy of x is kept: comparing while copying the
  // start in costs one pass, where a copy and a comparison took two, 1 ms of a realtime frame.)
  std::vector<float> product;
  int product_channels = 0;
  bool start_product_reused = false;  // by the last solve
  // Whether `product` is P x for x as it stands (C channels, `rows` rows).
  bool holds_product_of_x(int C, std::int64_t rows) const {
    return product_channels == C && product.size() == static_cast<size_t>(rows * C);
  }
};
}  // namespace

struct Solver::Impl {
  ProblemSpec spec;
  SolveOptions options;
  std::vector<double> focal;
  ProblemViews views;
  std::unique_ptr<ForwardModel> model;
  std::vector<float> row_weights;   // per row of y (views x kept rows)
  // SART's scaling of each row's residual: w / (P 1), 0 where the row sees nothing.
  std::vector<float> row_scales;
  // SART's step per layer pixel: 1 / (P^T w), 0 where no weighted row sees the pixel; with a prior
  // mu, 1 / (P^T w + mu).
  std::vector<float> col_steps;
  double weight_total = 0;
  IterationBuffers buffers;
  // Fast targets of a stream: from the second solve on, only the retinal tiles a change of the
  // scene reaches are rendered again (a one-shot solve keeps no frame).
  std::unique_ptr<detail::FastTargetRenderer> fast_targets;
  // What render_targets() left for the next solve: the channels it rendered (0: nothing) and
  // its report and time.
  int rendered_channels = 0;
  detail::FastTargetReport rendered_report;
  double rendered_s = 0;
  int solves = 0;
  // The stream's renderer, made on first use.
  Status make_fast_targets() {
    if (fast_targets) return Status::Ok();
    FRO_ASSIGN_OR_RETURN(fast_targets, detail::FastTargetRenderer::create(detail::FastTargetGeometry{
                                           detail::rig_fov(spec.stack), model->setup().views, spec.retina, model->kept_rows(0)}));
    return Status::Ok();
  }
  MemoryEstimate memory;
  double setup_s = 0;
  // skip_unchanged: the rows each block frame starts from.
  detail::BlockRowCycle block_rows;
};

namespace detail {
std::vector<IndexRange> BlockRowCycle::next(const std::vector<IndexRange>& changed, std::int64_t R, int views, int settle_frames,
                                            double refresh_share) {
  // Their union, marked row by row and read back as runs: the frames' changes are tens of
  // thousands of short runs, and sorting them all took 0.5 ms of a realtime frame.
  const std::int64_t rows = R * views;
  marks_.assign(static_cast<size_t>(rows), 0);
  auto mark = [&](IndexRange r) {
    const std::int64_t b = std::clamp<std::int64_t>(r.begin, 0, rows), e = std::clamp<std::int64_t>(r.end, 0, rows);
    if (b < e) std::fill(marks_.begin() + b, marks_.begin() + e, std::uint8_t{1});
  };
  for (const IndexRange& r : changed) mark(r);
  for (const auto& earlier : recent_)
    for (const IndexRange& r : earlier) mark(r);
  recent_.push_back(changed);
  while (static_cast<int>(recent_.size()) > settle_frames - 1) recent_.pop_front();
  const std::int64_t n = std::min<std::int64_t>(R, static_cast<std::int64_t>(std::ceil(refresh_share * static_cast<double>(R))));
  if (n > 0 && R > 0) {
    const std::int64_t a = cursor_ % R;
    cursor_ = (a + n) % R;
    for (int v = 0; v < views; ++v) {
      const std::int64_t base = static_cast<std::int64_t>(v) * R;
      if (a + n <= R) {
        mark({base + a, base + a + n});
      } else {  // wraps: the view's start, then its end
        mark({base, base + a + n - R});
        mark({base + a, base + R});
      }
    }
  }
  std::vector<IndexRange> out;
  const std::uint8_t *first = marks_.data(), *end = first + rows;
  for (const std::uint8_t* a = std::find(first, end, std::uint8_t{1}); a != end;) {
    const std::uint8_t* b = std::find(a, end, std::uint8_t{0});
    out.push_back({a - first, b - first});
    a = std::find(b, end, std::uint8_t{1});
  }
  return out;
}
}  // namespace detail

Solver::Solver() : impl_(new Impl) {}
Solver::~Solver() = default;
const ForwardModel* Solver::model() const { return impl_->model.get(); }
const ProblemSpec& Solver::spec() const { return impl_->spec; }
const SolveOptions& Solver::options() const { return impl_->options; }
void Solver::set_skip_unchanged(bool on) { impl_->options.skip_unchanged = on; }

Result<std::unique_ptr<Solver>> Solver::create(const ProblemSpec& spec, const SolveOptions& options) {
  const double t0 = now_s();
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(options));
  // Colour is the worst case for the estimate; the real channel count comes with the scene.
  FRO_ASSIGN_OR_RETURN(MemoryEstimate mem, estimate_memory(spec, options, 3));
  std::unique_ptr<Solver> s(new Solver());
  Impl& im = *s->impl_;
  im.spec = spec;
  im.options = options;
  im.memory = mem;
  im.focal = resolve_focal_depths(spec, nullptr);
  if (options.threads > 0) omp_set_num_threads(options.threads);
  if (options.method != Method::kBlend) {
    im.views = build_views(spec, options, im.focal);
    if (options.method != Method::kLfs && (spec.weights == WeightKind::kStep || spec.weight_params.min_row_weight > 0) &&
        im.views.kept_rows.empty())
      return InvalidArgument(spec.weights == WeightKind::kStep
                                 ? "weights: every retinal row has weight zero (step weights with a fovea of " +
                                       std::to_string(spec.weight_params.fovea_half_angle_deg) +
                                       " deg keep no pixel of this retina); nothing to fit"
                                 : "weights: min_row_weight " + std::to_string(spec.weight_params.min_row_weight) +
                                       " drops every retinal row of this retina; nothing to fit");
    ModelSetup setup;
    setup.stack = spec.stack;
    setup.retina = spec.retina;
    setup.views = im.views.views;
    setup.kept_rows = im.views.kept_rows;
    const std::uint64_t budget = effective_memory_budget(spec);
    const std::uint64_t left = budget > mem.total() ? budget - mem.total() : 0;
    setup.precompute_budget_bytes = std::min<std::uint64_t>(left, std::uint64_t{8} << 30);
    FRO_ASSIGN_OR_RETURN(im.model, make_forward_model(options.model, std::move(setup)));
    const std::int64_t R = im.model->rows_per_view(), rows = im.model->rows();
    im.row_weights.resize(static_cast<size_t>(rows));
    for (int v = 0; v < im.model->num_views(); ++v)
      std::copy(im.views.row_weights.begin(), im.views.row_weights.end(), im.row_weights.begin() + v * R);
    im.weight_total = std::accumulate(im.row_weights.begin(), im.row_weights.end(), 0.0);
    if (!(im.weight_total > 0))
      return InvalidArgument("weights: every retinal row has weight zero (" + to_string(spec.weights) +
                             " weights over this retina); nothing to fit");
    std::vector<float> rs = im.model->row_sums();
    std::vector<float> cs = im.model->column_sums(im.row_weights.data());
    im.row_scales.resize(rs.size());
    im.col_steps.resize(cs.size());
    for (size_t i = 0; i < rs.size(); ++i) im.row_scales[i] = im.row_weights[i] * (rs[i] > 1e-12f ? 1.f / rs[i] : 0.f);
    const float mu = static_cast<float>(options.prior_weight);
    for (size_t i = 0; i < cs.size(); ++i)
      im.col_steps[i] = mu > 0 ? 1.f / (cs[i] + mu) : (cs[i] > 1e-12f ? 1.f / cs[i] : 0.f);
  }
  im.setup_s = now_s() - t0;
  return s;
}

namespace {

// Copies interleaved C-channel layer images to x (x[(layer_offset + pixel) * C + c]) or back.
void copy_layers(std::vector<cv::Mat>& layers, const optics::LayerStack& stack, int C, float* x, bool to_x) {
  std::int64_t off = 0;
  for (size_t j = 0; j < layers.size(); ++j) {
    cv::Mat& m = layers[j];
    const int nc = m.channels();
    // Both threads: a realtime frame's layers are 5.9 MB, new pages each frame (0.6 ms on one).
#pragma omp parallel for schedule(static) if (m.total() * C > 65536)
    for (int r = 0; r < m.rows; ++r) {
      float* xr = x + (off + static_cast<std::int64_t>(r) * m.cols) * C;
      float* row = m.ptr<float>(r);
      if (nc == C) {
        const size_t n = static_cast<size_t>(m.cols) * C;
        if (to_x) std::copy(row, row + n, xr);
        else std::copy(xr, xr + n, row);
        continue;
      }
      // A start with other channels than the scene (pack_channel's rule: the last one repeats).
      for (int k = 0; k < m.cols; ++k)
        for (int c = 0; c < C; ++c) {
          if (to_x) xr[k * C + c] = row[k * nc + std::min(c, nc - 1)];
          else if (c < nc) row[k * nc + c] = xr[k * C + c];
        }
    }
    off += stack.layers[j].sampling.pixel_count();
  }
}

// Copies layer images of C channels (as x holds them) to x, clamped to [0, 1]. Returns whether x
// held exactly these values before (float ==), which says whether a product of x still holds.
bool copy_clamped_layers(const std::vector<cv::Mat>& layers, int C, float* x) {
  std::int64_t off = 0;
  bool same = true;
  for (const cv::Mat& m : layers) {
    const int n_rows = m.rows;
    const std::int64_t n = static_cast<std::int64_t>(m.cols) * C;
#pragma omp parallel for schedule(static) reduction(&& : same) if (n * n_rows > 65536)
    for (int r = 0; r < n_rows; ++r) {
      const float* row = m.ptr<float>(r);
      float* xr = x + (off + static_cast<std::int64_t>(r) * m.cols) * C;
      int differs = 0;
      std::int64_t i = 0;
#ifdef __AVX2__
      const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.f);
      __m256 any = zero;
      for (; i + 8 <= n; i += 8) {
        // std::clamp(v, 0, 1) lane by lane: max(0, v) is 0 > v ? 0 : v and min(1, w) is 1 < w ? 1 : w,
        // so -0 and NaN pass as std::clamp passes them. The comparison is float == (unordered
        // counts as a difference).
        const __m256 v = _mm256_min_ps(one, _mm256_max_ps(zero, _mm256_loadu_ps(row + i)));
        any = _mm256_or_ps(any, _mm256_cmp_ps(_mm256_loadu_ps(xr + i), v, _CMP_NEQ_UQ));
        _mm256_storeu_ps(xr + i, v);
      }
      differs = _mm256_movemask_ps(any);
#endif
      for (; i < n; ++i) {
        const float v = std::clamp(row[i], 0.f, 1.f);
        differs |= !(xr[i] == v);
        xr[i] = v;
      }
      same = same && differs == 0;
    }
    off += static_cast<std::int64_t>(m.rows) * m.cols;
  }
  return same;
}

// Ranges cut into pieces of at most `piece` indices, in order: the units of the block's parallel
// passes (fixed by the block, so sums over them have the same bits for any thread count).
std::vector<IndexRange> pieces_of(const std::vector<IndexRange>& ranges, std::int64_t piece) {
  std::vector<IndexRange> out;
  for (const IndexRange& r : ranges)
    for (std::int64_t i = r.begin; i < r.end; i += piece) out.push_back({i, std::min(r.end, i + piece)});
  return out;
}

// [0, n) less the ascending, disjoint `ranges`.
std::vector<IndexRange> complement_of(const std::vector<IndexRange>& ranges, std::int64_t n) {
  std::vector<IndexRange> out;
  std::int64_t at = 0;
  for (const IndexRange& r : ranges) {
    if (r.begin > at) out.push_back({at, r.begin});
    at = r.end;
  }
  if (at < n) out.push_back({at, n});
  return out;
}

// ordered_sums over pieces: term(i0, i1, acc) per piece, added in piece order.
template <int kC, typename Term>
std::vector<double> ordered_piece_sums(const std::vector<IndexRange>& pieces, int C, Term&& term) {
  const int nc = kC > 0 ? kC : C;
  const std::int64_t n = static_cast<std::int64_t>(pieces.size());
  std::vector<double> partial(static_cast<size_t>(n * nc), 0.0);
#pragma omp parallel for schedule(static) if (range_count(pieces) > 32768)
  for (std::int64_t k = 0; k < n; ++k) term(pieces[static_cast<size_t>(k)].begin, pieces[static_cast<size_t>(k)].end, partial.data() + k * nc);
  std::vector<double> total(static_cast<size_t>(nc), 0.0);
  for (std::int64_t k = 0; k < n; ++k)
    for (int c = 0; c < nc; ++c) total[c] += partial[static_cast<size_t>(k * nc + c)];
  return total;
}

// Sums over i in [0, n) for each of C channels: term(i0, i1, acc) adds the channels' shares of
// [i0, i1) to acc[c]; the range is cut in fixed chunks added in chunk order, so the bits are the
// same whatever the thread count (an OpenMP reduction adds the threads' partial sums in the order
// they arrive).
template <int kC, typename Term>
std::vector<double> ordered_sums(std::int64_t n, int C, Term&& term) {
  return ordered_piece_sums<kC>(pieces_of({{0, n}}, 16384), C, std::forward<Term>(term));
}

// sart_step for the channels still active (the others have converged and stay as they are).
void sart_step_active(int C, std::int64_t i0, std::int64_t i1, const std::vector<char>& active, const float* grad, const float* col_step,
                      float lambda, float mu, const float* x0, float* x) {
  for (std::int64_t i = i0; i < i1; ++i)
    for (int c = 0; c < C; ++c) {
      const std::int64_t e = i * C + c;
      if (!active[c]) continue;
      const float d = mu > 0 ? (grad[e] + mu * (x0[e] - x[e])) * col_step[i] : grad[e] * col_step[i];
      x[e] = std::clamp(x[e] + lambda * d, 0.f, 1.f);
    }
}

// What the iterations of one solve read: the model, the targets and SART's scalings.
struct IterationProblem {
  const ForwardModel* model = nullptr;
  int channels = 1;
  const float* targets = nullptr;  // b[r * C + c]
  const float* row_weights = nullptr;
  const float* row_scales = nullptr;  // w / (P 1) per row
  const float* col_steps = nullptr;
  double weight_total = 1;
  const SolveOptions* options = nullptr;
  const ProblemBlock* block = nullptr;  // skip_unchanged / skip_empty: the block the iterations update (iterate_block)
};

// One channel's course through the iterations.
struct ChannelOutcome {
  std::vector<double> history;
  int iterations = 0;
  Termination termination = Termination::kIterationLimit;
};

// The channels' courses through one solve's iterations: what each ran and why it stopped. A
// converged channel stops changing while the others go on; a cancel ends all.
struct ChannelCourses {
  std::vector<ChannelOutcome> out;
  std::vector<char> active;
  int n_active;
  explicit ChannelCourses(int C) : out(static_cast<size_t>(C)), active(static_cast<size_t>(C), 1), n_active(C) {}
  void freeze(int c, int iterations, Termination t) {
    out[c].iterations = iterations;
    out[c].termination = t;
    active[c] = 0;
    --n_active;
  }
  void cancel_all(int it) {
    for (size_t c = 0; c < active.size(); ++c)
      if (active[c]) freeze(static_cast<int>(c), it, Termination::kCancelled);
  }
  // SART's iteration `it` (from 0) ended with RMS `next`: each active channel's history, and its
  // stop when the residual's relative drop fell below `tolerance` (0: never) or it reached 0.
  void record_sart(const std::vector<double>& next, std::vector<double>& rms, int it, double tolerance) {
    for (size_t c = 0; c < active.size(); ++c) {
      if (!active[c]) continue;
      out[c].history.push_back(next[c]);
      const bool flat = tolerance > 0 && rms[c] > 0 && (rms[c] - next[c]) / rms[c] < tolerance && next[c] <= rms[c];
      rms[c] = next[c];
      if (flat || rms[c] == 0) freeze(static_cast<int>(c), it + 1, Termination::kConverged);
    }
  }
  // The channels still running ran `it` iterations: the iteration limit.
  void reach_limit(int it) {
    for (size_t c = 0; c < active.size(); ++c)
      if (active[c]) out[c].iterations = it;
  }
};

// SART or FISTA over all C channels at once on interleaved layers x[i * C + c]: one batched apply
// and one batched adjoint per iteration serve every channel. Each channel keeps its own course: its
// own prior (x0), tolerance stop (a converged channel stops changing while the others go on) and
// FISTA momentum; a cancel ends all. kC: the channel count at compile time (0: C at run time).
template <int kC>
std::vector<ChannelOutcome> iterate_channels(const IterationProblem& pb, IterationBuffers& buf) {
  const ForwardModel& P = *pb.model;
  const SolveOptions& o = *pb.options;
  const int C = kC > 0 ? kC : pb.channels;
  const std::int64_t rows = P.rows(), cols = P.cols();
  const float* b = pb.targets;
  const float* wr = pb.row_weights;
  const float* row_scales = pb.row_scales;
  const float* ics = pb.col_steps;
  const float lambda = static_cast<float>(o.relaxation);
  // With a prior the correction gains mu (l0 - l), l0 the start of the channel.
  const float mu = static_cast<float>(o.prior_weight);
  std::vector<float>& x = buf.x;
  std::vector<float>& x0 = buf.x0;
  if (mu > 0) x0 = x;
  // res holds P z, then in place the scaled residual SART's adjoint takes: one pass over the rows
  // per iteration instead of three (the rows outnumber the layer pixels 7 to 1 in the offline case).
  // The last residual of a solve computes P x into `product` instead and keeps it there, for the
  // next solve's start (in place every time, the offline case ran 8 % faster than out of place).
  std::vector<float>&res = buf.res, &product = buf.product, &grad = buf.grad, &prev = buf.prev, &extr = buf.extr;
  // The start's product is known when the previous solve ended on these very layers.
  const bool start_product_known = buf.holds_product_of_x(C, rows);
  buf.product_channels = 0;  // invalid until this solve ends
  buf.start_product_reused = start_product_known;
  res.resize(static_cast<size_t>(rows * C));  // overwritten in full by the products
  product.resize(static_cast<size_t>(rows * C));
  bool product_is_of_x = start_product_known;  // product holds P x for the current x
  grad.resize(static_cast<size_t>(cols * C));
  ChannelCourses courses(C);
  std::vector<ChannelOutcome>& out = courses.out;
  const std::vector<char>& active = courses.active;
  const int& n_active = courses.n_active;
  // residual(z, known, keep): res = W M (b - P z), SART's scaled residual, with P z computed in
  // res itself; with `keep` (the solve's last residual, z = x) computed into `product` and kept;
  // with `known` (z = x, product_is_of_x) read from `product`. Returns per channel the weighted
  // RMS of b - P z (summed in fixed chunks: the same bits for any thread count).
  auto residual = [&](const std::vector<float>& z, bool known = false, bool keep = false) {
    float* prod = known || keep ? product.data() : res.data();
    if (!known) P.apply_channels(z.data(), prod, C);
    product_is_of_x = known || keep;
    std::vector<double> acc = ordered_sums<kC>(rows, C, [&](std::int64_t i0, std::int64_t i1, double* a) {
      detail::scaled_residual(C, i0, i1, b, wr, row_scales, prod, res.data(), a);
    });
    for (double& v : acc) v = std::sqrt(v / pb.weight_total);
    return acc;
  };
  // SART's correction direction at z for channel c, from grad = P^T res: D (P^T res + mu (x0 - z)).
  auto direction = [&](std::int64_t e, std::int64_t i, const std::vector<float>& z) {
    return mu > 0 ? (grad[e] + mu * (x0[e] - z[e])) * ics[i] : grad[e] * ics[i];
  };

  std::vector<double> rms = residual(x, start_product_known, o.iterations == 0);
  for (int c = 0; c < C; ++c) out[c].history.push_back(rms[c]);
  int it = 0;
  if (o.solver == SolverKind::kSart) {
    for (; it < o.iterations && n_active > 0; ++it) {
      if (o.cancel && o.cancel()) {
        courses.cancel_all(it);
        break;
      }
      P.adjoint_channels(res.data(), grad.data(), C);
      // The correction and the clamped step in one pass over the columns.
      if (n_active == C) {
        constexpr std::int64_t kBlock = 8192;
        const std::int64_t blocks = (cols + kBlock - 1) / kBlock;
#pragma omp parallel for if (cols > 32768)
        for (std::int64_t k = 0; k < blocks; ++k)
          detail::sart_step(C, k * kBlock, std::min(cols, (k + 1) * kBlock), grad.data(), ics, lambda, mu, mu > 0 ? x0.data() : nullptr,
                            x.data());
      } else {  // some channels have converged and stay as they are
#pragma omp parallel for if (cols > 32768)
        for (std::int64_t i = 0; i < cols; ++i)
          sart_step_active(C, i, i + 1, active, grad.data(), ics, lambda, mu, mu > 0 ? x0.data() : nullptr, x.data());
      }
      const std::vector<double> next = residual(x, false, /*keep=*/it + 1 == o.iterations);
      courses.record_sart(next, rms, it, o.tolerance);
    }
  } else {
    // FISTA on SART's weighted objective with SART's diagonal preconditioner (step lambda <= 1 is
    // within the Lipschitz bound), with gradient-based adaptive restart. One apply and one adjoint
    // per iteration, as SART: the residual taken is the extrapolated point's (the history holds
    // those), and x's own residual is computed once at the end.
    prev = x;
    extr = x;
    std::vector<double> t(static_cast<size_t>(C), 1.0), tn(static_cast<size_t>(C));
    std::vector<float> beta(static_cast<size_t>(C));
    for (; it < o.iterations && n_active > 0; ++it) {
      if (o.cancel && o.cancel()) {
        courses.cancel_all(it);
        break;
      }
      if (it > 0) {
        const std::vector<double> ry = residual(extr);  // leaves product_is_of_x false
        for (int c = 0; c < C; ++c) {
          if (!active[c]) continue;
          const bool flat = o.tolerance > 0 && rms[c] > 0 && std::abs(rms[c] - ry[c]) / rms[c] < o.tolerance;
          out[c].history.push_back(ry[c]);
          rms[c] = ry[c];
          if (flat || ry[c] == 0) courses.freeze(c, it, Termination::kConverged);
        }
        if (n_active == 0) break;
      }
      P.adjoint_channels(res.data(), grad.data(), C);
      const std::vector<double> restart_dot = ordered_sums<kC>(cols, C, [&](std::int64_t i0, std::int64_t i1, double* a) {
        for (std::int64_t i = i0; i < i1; ++i)
          for (int c = 0; c < C; ++c) {
            if (!active[c]) continue;
            const std::int64_t e = i * C + c;
            const float xn = std::clamp(extr[e] + lambda * direction(e, i, extr), 0.f, 1.f);
            x[e] = xn;
            a[c] += ics[i] > 0 ? static_cast<double>(extr[e] - xn) * (xn - prev[e]) / ics[i] : 0.0;
          }
      });
      product_is_of_x = false;  // x changed
      for (int c = 0; c < C; ++c) {
        tn[c] = (1 + std::sqrt(1 + 4 * t[c] * t[c])) / 2;
        if (restart_dot[c] > 0) tn[c] = 1, t[c] = 1;
        beta[c] = static_cast<float>((t[c] - 1) / tn[c]);
      }
#pragma omp parallel for if (cols > 32768)
      for (std::int64_t i = 0; i < cols; ++i)
        for (int c = 0; c < C; ++c) {
          const std::int64_t e = i * C + c;
          if (!active[c]) continue;
          extr[e] = std::clamp(x[e] + beta[c] * (x[e] - prev[e]), 0.f, 1.f);
          prev[e] = x[e];
        }
      for (int c = 0; c < C; ++c)
        if (active[c]) t[c] = tn[c];
    }
  }
  courses.reach_limit(it);
  if (o.solver == SolverKind::kFista &&
      std::any_of(out.begin(), out.end(), [](const ChannelOutcome& ch) { return ch.iterations > 0; })) {
    const std::vector<double> last = residual(x, false, /*keep=*/true);
    for (int c = 0; c < C; ++c)
      if (out[c].iterations > 0) out[c].history.push_back(last[c]);
  }
  // Kept when the last residual was of the final x with `keep` (not after a tolerance stop or a
  // cancel: the next solve then computes its start's product itself).
  if (product_is_of_x) buf.product_channels = C;
  return out;
}
// skip_empty: a block of lit rows is refused when it holds more than this share of the rows. Why:
// a block's iterations cost about what the plain ones cost on its share of the rows plus its own
// making (a block of every row: 63.2-68.1 ms a realtime frame against 63.3-64.0 ms plain,
// docs/PERFORMANCE.md, session 9), so above this the saving is within the noise.
constexpr double kMaxEmptyBlockRowShare = 0.85;

// The rows whose target (planar, targets[c * rows + r]) or product (interleaved, product[r * C + c])
// is non-zero in some channel, as ascending disjoint ranges.
std::vector<IndexRange> lit_rows(const float* targets, const float* product, std::int64_t rows, int C) {
  const std::vector<IndexRange> pieces = pieces_of({IndexRange{0, rows}}, 16384);
  std::vector<std::vector<IndexRange>> found(pieces.size());
#pragma omp parallel for schedule(static) if (rows > 32768)
  for (std::int64_t k = 0; k < static_cast<std::int64_t>(pieces.size()); ++k) {
    std::vector<IndexRange>& runs = found[static_cast<size_t>(k)];
    for (std::int64_t r = pieces[static_cast<size_t>(k)].begin; r < pieces[static_cast<size_t>(k)].end; ++r) {
      bool lit = false;
      for (int c = 0; c < C && !lit; ++c) lit = targets[static_cast<size_t>(c) * rows + r] != 0.f || product[r * C + c] != 0.f;
      if (!lit) continue;
      if (!runs.empty() && runs.back().end == r) ++runs.back().end;
      else runs.push_back({r, r + 1});
    }
  }
  std::vector<IndexRange> out;
  for (const auto& runs : found)
    for (const IndexRange& run : runs) {
      if (!out.empty() && out.back().end == run.begin) out.back().end = run.end;
      else out.push_back(run);
    }
  return out;
}

// Block-coordinate SART (SolveOptions::skip_unchanged, skip_empty) over all C channels: x changes on the
// block's columns only, so P x changes on the block's rows only. `product` holds P x on every row
// throughout (kept from the previous solve, or computed once), the rows outside the block keep the
// start's residual (summed once, for the reported RMS over every row), and each iteration takes one
// adjoint and one apply of the block. Every channel keeps its own course, as in iterate_channels.
template <int kC>
std::vector<ChannelOutcome> iterate_block(const IterationProblem& pb, IterationBuffers& buf) {
  const ForwardModel& P = *pb.model;
  const ProblemBlock& blk = *pb.block;
  const SolveOptions& o = *pb.options;
  const int C = kC > 0 ? kC : pb.channels;
  const std::int64_t rows = P.rows(), cols = P.cols();
  const float* ics = pb.col_steps;
  const float lambda = static_cast<float>(o.relaxation);
  const float mu = static_cast<float>(o.prior_weight);
  std::vector<float>& x = buf.x;
  std::vector<float>& x0 = buf.x0;
  if (mu > 0) x0 = x;
  std::vector<float>&res = buf.res, &product = buf.product, &grad = buf.grad;
  const bool start_product_known = buf.holds_product_of_x(C, rows);
  buf.product_channels = 0;  // invalid until this solve ends
  buf.start_product_reused = start_product_known;
  res.resize(static_cast<size_t>(rows * C));
  product.resize(static_cast<size_t>(rows * C));
  grad.resize(static_cast<size_t>(cols * C));
  if (!start_product_known) P.apply_channels(x.data(), product.data(), C);
  const std::vector<IndexRange> row_pieces = pieces_of(blk.rows, 16384), col_pieces = pieces_of(blk.columns, 8192),
                                rest_pieces = pieces_of(complement_of(blk.rows, rows), 16384);
  const std::int64_t block_cols = range_count(blk.columns);
  // The residual's sums over `pieces`, and the residual itself where `keep` (the adjoint reads the
  // block's rows only).
  auto residual_sums = [&](const std::vector<IndexRange>& pieces, bool keep) {
    return ordered_piece_sums<kC>(pieces, C, [&](std::int64_t i0, std::int64_t i1, double* a) {
      detail::scaled_residual(C, i0, i1, pb.targets, pb.row_weights, pb.row_scales, product.data(), keep ? res.data() : nullptr, a);
    });
  };
  const std::vector<double> rest = residual_sums(rest_pieces, false);  // the same after every iteration
  auto rms_with = [&](const std::vector<double>& inside) {
    std::vector<double> out(static_cast<size_t>(C));
    for (int c = 0; c < C; ++c) out[c] = std::sqrt((rest[c] + inside[c]) / pb.weight_total);
    return out;
  };
  ChannelCourses courses(C);
  std::vector<ChannelOutcome>& out = courses.out;
  const std::vector<char>& active = courses.active;
  const int& n_active = courses.n_active;
  std::vector<double> rms = rms_with(residual_sums(row_pieces, true));
  for (int c = 0; c < C; ++c) out[c].history.push_back(rms[c]);
  const std::int64_t n_col_pieces = static_cast<std::int64_t>(col_pieces.size());
  int it = 0;
  for (; it < o.iterations && n_active > 0; ++it) {
    if (o.cancel && o.cancel()) {
      courses.cancel_all(it);
      break;
    }
    P.adjoint_block(blk, res.data(), grad.data(), C);
#pragma omp parallel for if (block_cols > 32768)
    for (std::int64_t k = 0; k < n_col_pieces; ++k) {
      const IndexRange p = col_pieces[static_cast<size_t>(k)];
      if (n_active == C) {
        detail::sart_step(C, p.begin, p.end, grad.data(), ics, lambda, mu, mu > 0 ? x0.data() : nullptr, x.data());
        continue;
      }
      sart_step_active(C, p.begin, p.end, active, grad.data(), ics, lambda, mu, mu > 0 ? x0.data() : nullptr, x.data());
    }
    P.apply_block(blk, x.data(), product.data(), C);
    const std::vector<double> next = rms_with(residual_sums(row_pieces, true));
    courses.record_sart(next, rms, it, o.tolerance);
  }
  courses.reach_limit(it);
  buf.product_channels = C;  // product is P x on every row, whatever ended the solve
  return out;
}
}  // namespace

Result<detail::FastTargetReport> Solver::render_targets(const Scene& scene) {
  Impl& im = *impl_;
  im.rendered_channels = 0;
  if (im.options.method == Method::kBlend || !im.model || im.options.targets != TargetKind::kFast)
    return FailedPrecondition("render_targets: only a model-based solve with fast targets has a target renderer");
  FRO_RETURN_IF_ERROR(validate(scene));
  const double t0 = now_s();
  FRO_RETURN_IF_ERROR(im.make_fast_targets());
  const int channels = scene.channels();
  FRO_ASSIGN_OR_RETURN(im.rendered_report, im.fast_targets->render(scene, channels));
  im.rendered_channels = channels;
  im.rendered_s = now_s() - t0;
  return im.rendered_report;
}

void Solver::reset_targets() {
  impl_->rendered_channels = 0;
  if (impl_->fast_targets) impl_->fast_targets->reset();
}

Result<SolveResult> Solver::solve(const Scene& scene, const std::vector<cv::Mat>* warm_start, bool targets_rendered) {
  const double t0 = now_s();
  Impl& im = *impl_;
  const int rendered_channels = std::exchange(im.rendered_channels, 0);  // good for this solve only
  if (targets_rendered && rendered_channels != scene.channels())
    return FailedPrecondition(rendered_channels == 0 ? "solve: targets_rendered, but render_targets() did not render this solve's targets"
                                                     : "solve: targets_rendered, but render_targets() rendered another channel count");
  FRO_RETURN_IF_ERROR(validate(scene));
  const SolveOptions& o = im.options;
  const ProblemSpec& spec = im.spec;
  const int channels = scene.channels();
  SolveResult result;
  SolveSummary& sum = result.summary;
  sum.method = to_string(o.method);
  sum.model = o.method == Method::kBlend ? "none" : to_string(o.model);
  sum.solver = o.method == Method::kBlend ? "closed_form" : to_string(o.solver);
  sum.targets = o.method == Method::kBlend ? "none" : to_string(o.targets);
  sum.channels = channels;
  sum.focal_depths_d = im.focal;
  sum.memory = im.memory;
  sum.peak_memory_estimate_bytes = im.memory.total() + (im.model ? im.model->memory_bytes() : 0);

  // The start.
  StartKind start = warm_start ? StartKind::kWarm : o.start;
  if (start == StartKind::kAuto) start = StartKind::kBlend;
  std::vector<cv::Mat> layers;
  const std::vector<cv::Mat>* warm_same_channels = nullptr;  // a warm start x reads directly
  if (o.method == Method::kBlend || start == StartKind::kBlend) {
    FRO_ASSIGN_OR_RETURN(layers, linear_blend(scene, spec.stack));
  } else if (start == StartKind::kWarm) {
    const std::vector<cv::Mat>& warm = warm_start ? *warm_start : o.warm_start;
    FRO_RETURN_IF_ERROR(detail::check_layers(warm, spec.stack, "warm_start"));
    for (size_t j = 0; j < warm.size(); ++j)
      if (!detail::value_range(warm[j]).finite)
        return InvalidArgument("warm_start: layer " + std::to_string(j) + " holds NaN or infinite values");
    if (warm.front().channels() == channels) {
      // The common case, a stream's previous layers: read into x clamped in one pass below (a
      // clone, a min and a max of them cost about 2 ms per realtime frame); `layers` only
      // receives the result.
      warm_same_channels = &warm;
      for (const auto& w : warm) layers.emplace_back(w.rows, w.cols, w.type());
    } else {
      for (const auto& w : warm) {
        cv::Mat m;
        if (w.channels() == 1) cv::merge(std::vector<cv::Mat>{w, w, w}, m);
        else cv::cvtColor(w, m, cv::COLOR_BGR2GRAY);
        layers.push_back(cv::max(cv::min(m, 1.0), 0.0));
      }
    }
  } else {
    const double v = start == StartKind::kHalf ? 0.5 : 0.0;
    for (const auto& l : spec.stack.layers)
      layers.emplace_back(l.sampling.height, l.sampling.width, CV_MAKETYPE(CV_32F, channels), cv::Scalar::all(v));
  }
  sum.start = to_string(start);
  if (o.method == Method::kBlend) {
    sum.termination = Termination::kClosedForm;
    sum.time_s = now_s() - t0;
    sum.setup_s = sum.time_s;
    result.layers = std::move(layers);
    return result;
  }

  const ForwardModel& P = *im.model;
  const std::int64_t rows = P.rows(), cols = P.cols(), R = P.rows_per_view();
  sum.rows = rows;
  sum.cols = cols;
  sum.views = P.num_views();
  // Targets for every view's kept rows, planar: targets[c * rows + r].
  std::vector<float> own_targets;
  const std::vector<float>* planar_targets = &own_targets;
  const double t_targets = now_s();
  double targets_before_s = 0;  // rendered by render_targets()
  std::string targets_full_reason = "the targets are traced, not a stream's fast targets";  // empty: incremental
  if (targets_rendered) {
    sum.targets_tile_fraction = im.rendered_report.full ? 1.0 : im.rendered_report.tile_fraction();
    targets_full_reason = im.rendered_report.full ? "the targets were rendered in full (" + im.rendered_report.full_reason + ")" : "";
    planar_targets = &im.fast_targets->targets();
    targets_before_s = im.rendered_s;
  } else if (o.targets == TargetKind::kFast && (im.solves > 0 || o.skip_unchanged)) {
    // A stream's renderer (skip_unchanged asks for a stream: its first frame already keeps what the
    // second one's block needs to know of the changes).
    FRO_RETURN_IF_ERROR(im.make_fast_targets());
    FRO_ASSIGN_OR_RETURN(const detail::FastTargetReport report, im.fast_targets->render(scene, channels));
    sum.targets_tile_fraction = report.full ? 1.0 : report.tile_fraction();
    planar_targets = &im.fast_targets->targets();
    targets_full_reason = report.full ? "the targets were rendered in full (" + report.full_reason + ")" : "";
  } else if (o.targets == TargetKind::kFast) {
    targets_full_reason = "the stream's first solve renders its targets in full";
    own_targets.resize(static_cast<size_t>(rows) * channels);
    FRO_RETURN_IF_ERROR(detail::render_scene_targets_fast(scene, detail::rig_fov(spec.stack), P.setup().views, spec.retina,
                                                          P.kept_rows(0), channels, own_targets));
  } else {
    own_targets.resize(static_cast<size_t>(rows) * channels);
    std::vector<float>& targets = own_targets;
    const detail::PreparedScene prepared = detail::prepare_scene(scene, detail::rig_fov(spec.stack), channels);
    std::vector<float> planar(static_cast<size_t>(R) * channels);
    for (int v = 0; v < P.num_views(); ++v) {
      detail::render_scene_pixels(prepared, P.setup().views[v], spec.retina, P.kept_rows(v), planar.data());
      for (int c = 0; c < channels; ++c)
        std::copy(planar.begin() + c * R, planar.begin() + (c + 1) * R, targets.begin() + c * rows + v * R);
    }
  }
  ++im.solves;
  const std::vector<float>& targets = *planar_targets;
  sum.targets_s = targets_before_s + (now_s() - t_targets);
  sum.setup_s = im.setup_s + targets_before_s + (now_s() - t0);
  const double t_iter = now_s();

  // All channels at once: x and the targets interleaved (x[i * C + c], b[r * C + c]); the targets
  // are rendered planar (targets[c * rows + r]) and transposed once here.
  const int C = channels;
  IterationBuffers& buf = im.buffers;
  std::vector<float>& x = buf.x;
  x.resize(static_cast<size_t>(cols) * C);  // overwritten in full below
  if (warm_same_channels) {
    // The last solve's product stays good when this start is the x it ended on.
    if (!copy_clamped_layers(*warm_same_channels, C, x.data())) buf.product_channels = 0;
  } else if (C == 1) {
    buf.product_channels = 0;
    detail::pack_channel(layers, 0, spec.stack, x.data());
  } else {
    buf.product_channels = 0;
    copy_layers(layers, spec.stack, C, x.data(), /*to_x=*/true);
  }
  // A stream's renderer keeps its targets interleaved too; other targets are transposed here.
  const float* interleaved_targets = targets.data();
  if (C > 1) {
    const detail::FastTargetRenderer* renderer = planar_targets == &own_targets ? nullptr : im.fast_targets.get();
    interleaved_targets = renderer ? renderer->interleaved_targets() : nullptr;
    if (!interleaved_targets) {
      buf.targets.resize(targets.size());
#pragma omp parallel for schedule(static) if (rows > 32768)
      for (std::int64_t r = 0; r < rows; ++r)
        for (int c = 0; c < C; ++c) buf.targets[static_cast<size_t>(r * C + c)] = targets[static_cast<size_t>(c * rows + r)];
      interleaved_targets = buf.targets.data();
    }
  }
  // skip_unchanged: the block of what the changed target rows see, when this solve can take one.
  std::unique_ptr<ProblemBlock> block;
  if (o.skip_unchanged) {
    if (o.solver != SolverKind::kSart) sum.block_refused = "the solver is " + to_string(o.solver) + " (block updates are SART's)";
    else if (!warm_same_channels) sum.block_refused = "no warm start of the scene's channel count (a stream's frame starts from the previous layers)";
    else if (!targets_full_reason.empty()) sum.block_refused = targets_full_reason;
    else {
      Result<std::unique_ptr<ProblemBlock>> made = P.make_block(im.block_rows.next(im.fast_targets->changed_rows(), R, P.num_views(), o.settle_frames, o.refresh_share));
      if (made.ok()) block = std::move(*made), sum.block_from = "changed rows";
      else sum.block_refused = made.status().message();
    }
  }
  // skip_empty: the block of what the lit rows see (SolveOptions::skip_empty says why the layers are
  // the full solve's), when skip_unchanged took none.
  bool start_product_made_here = false;
  if (o.skip_empty && !block) {
    std::string refused;
    if (o.solver != SolverKind::kSart) {
      refused = "the solver is " + to_string(o.solver) + " (block updates are SART's)";
    } else {
      if (!buf.holds_product_of_x(C, rows)) {
        // The start's product: which rows it lights, and the iterations' first product (kept).
        buf.product.resize(static_cast<size_t>(rows * C));
        P.apply_channels(x.data(), buf.product.data(), C);
        buf.product_channels = C;
        start_product_made_here = true;
      }
      const std::vector<IndexRange> lit = lit_rows(targets.data(), buf.product.data(), rows, C);
      const std::int64_t n_lit = range_count(lit);
      // "n of the rows ... (more than 85 %)" when n is over the share, else empty.
      auto over_share = [&](std::int64_t n, const char* what) -> std::string {
        if (static_cast<double>(n) <= kMaxEmptyBlockRowShare * static_cast<double>(rows)) return "";
        return std::to_string(n) + " of the " + std::to_string(rows) + what + " (more than " +
               std::to_string(static_cast<int>(kMaxEmptyBlockRowShare * 100)) + " %)";
      };
      if (n_lit == rows) refused = "every row is lit (a target or the start's product is non-zero on every row)";
      else refused = over_share(n_lit, " rows are lit");  // the block would hold at least these
      if (refused.empty()) {
        Result<std::unique_ptr<ProblemBlock>> made = P.make_block(lit);
        if (!made.ok()) refused = made.status().message();
        else refused = over_share((*made)->row_count(), " rows are in the lit rows' block");
        if (refused.empty()) {
          block = std::move(*made);
          sum.block_from = "lit rows";
        }
      }
    }
    // skip_unchanged's reason stays first when it refused too.
    if (!block) sum.block_refused = sum.block_refused.empty() ? refused : sum.block_refused + "; skip_empty: " + refused;
    else sum.block_refused.clear();
  }
  IterationProblem pb;
  pb.block = block.get();
  pb.model = &P;
  pb.channels = C;
  pb.targets = interleaved_targets;
  pb.row_weights = im.row_weights.data();
  pb.row_scales = im.row_scales.data();
  pb.col_steps = im.col_steps.data();
  pb.weight_total = im.weight_total;
  pb.options = &o;
  const std::vector<ChannelOutcome> outcome =
      block ? (C == 1 ? iterate_block<1>(pb, buf) : (C == 3 ? iterate_block<3>(pb, buf) : iterate_block<0>(pb, buf)))
            : (C == 1 ? iterate_channels<1>(pb, buf) : (C == 3 ? iterate_channels<3>(pb, buf) : iterate_channels<0>(pb, buf)));
  if (block) {
    sum.block_update = true;
    sum.block_rows = block->row_count();
    sum.block_cols = block->column_count();
  }
  if (C == 1) detail::unpack_channel(x.data(), 0, spec.stack, layers);
  else copy_layers(layers, spec.stack, C, x.data(), /*to_x=*/false);
  // Reported as for one channel: channel 0's course; a cancel ends every channel.
  sum.residual_history = outcome[0].history;
  const int iterations_run = outcome[0].iterations;
  Termination termination = outcome[0].termination;
  for (const ChannelOutcome& ch : outcome)
    if (ch.termination == Termination::kCancelled) termination = Termination::kCancelled;
  sum.iterations = iterations_run;
  sum.termination = termination;
  sum.start_product_reused = buf.start_product_reused && !start_product_made_here;
  sum.solve_s = now_s() - t_iter;
  sum.time_s = im.setup_s + targets_before_s + (now_s() - t0);
  result.layers = std::move(layers);
  return result;
}

Result<SolveResult> solve(const Scene& scene, const ProblemSpec& spec, const SolveOptions& options) {
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(options));
  ProblemSpec resolved = spec;
  resolved.focal_depths_d = resolve_focal_depths(spec, &scene);
  FRO_RETURN_IF_ERROR(estimate_memory(resolved, options, scene.channels()).status());
  FRO_ASSIGN_OR_RETURN(auto solver, Solver::create(resolved, options));
  return solver->solve(scene);
}

}  // namespace fro::solver
