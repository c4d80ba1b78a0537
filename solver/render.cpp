#include "solver/render.h"

#include <algorithm>
#include <numeric>

#include "solver/fast_target_renderer.h"
#include "solver/forward_model.h"
#include "solver/ray_geometry.h"
#include "solver/targets.h"

namespace fro::solver {

namespace detail {

PreparedScene prepare_scene(const Scene& scene, std::pair<double, double> default_fov, int channels) {
  PreparedScene out;
  out.channels = channels;
  std::vector<size_t> order(scene.planes.size());
  std::iota(order.begin(), order.end(), 0);
  // Front to back: the nearest plane (largest diopter value) first; equal depths keep file order.
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return scene.planes[a].depth_d > scene.planes[b].depth_d; });
  for (size_t i : order) {
    const ScenePlane& p = scene.planes[i];
    PreparedPlane pp;
    const auto fov = p.fov_deg.value_or(default_fov);
    pp.sampling = {p.color.cols, p.color.rows, fov.first, fov.second};
    pp.depth_d = p.depth_d;
    std::vector<cv::Mat> ch;
    cv::split(p.color, ch);
    if (channels == 1 && ch.size() == 3) {
      cv::Mat mean = (ch[0] + ch[1] + ch[2]) / 3.0;
      ch = {mean};
    } else if (channels == 3 && ch.size() == 1) {
      ch = {ch[0], ch[0], ch[0]};
    }
    for (auto& c : ch) {
      cv::Mat cc = c.isContinuous() ? c : c.clone();
      pp.color.emplace_back(cc.ptr<float>(), cc.ptr<float>() + cc.total());
    }
    if (!p.alpha.empty()) {
      cv::Mat a = p.alpha.isContinuous() ? p.alpha : p.alpha.clone();
      pp.alpha.assign(a.ptr<float>(), a.ptr<float>() + a.total());
    }
    out.planes.push_back(std::move(pp));
  }
  return out;
}

namespace {
cv::Mat planar_to_image(const std::vector<float>& planar, const optics::ImageSampling& retina, int channels) {
  cv::Mat img(retina.height, retina.width, CV_MAKETYPE(CV_32F, channels));
  const size_t n = static_cast<size_t>(retina.pixel_count());
  for (size_t i = 0; i < n; ++i)
    for (int c = 0; c < channels; ++c) img.ptr<float>()[i * channels + c] = planar[c * n + i];
  return img;
}
}  // namespace

cv::Mat render_target_image(const PreparedScene& scene, const View& view, const optics::ImageSampling& retina) {
  const auto pixels = all_pixels(retina);
  std::vector<float> planar(pixels.size() * static_cast<size_t>(scene.channels));
  render_scene_pixels(scene, view, retina, pixels, planar.data());
  return planar_to_image(planar, retina, scene.channels);
}

void render_scene_pixels(const PreparedScene& scene, const View& view, const optics::ImageSampling& retina,
                         const std::vector<std::int32_t>& pixels, float* out) {
  const std::vector<PreparedPlane>& planes = scene.planes;
  const int channels = scene.channels;
  // The target sees the scene, not the layers: no per-layer count applies, so it takes the view's
  // finest sampling (scene_samples: its largest per-layer count), the best estimate of the pupil's
  // mean the view takes anywhere.
  const std::vector<optics::PupilSample>& samples = scene_samples(view);
  const size_t S = samples.size(), P = planes.size(), n = pixels.size();
  std::vector<PlaneMap> maps(S * P);
  for (size_t s = 0; s < S; ++s)
    for (size_t k = 0; k < P; ++k)
      maps[s * P + k] = make_plane_map(view, samples[s], retina, planes[k].depth_d, planes[k].sampling);
  const float sw = 1.f / static_cast<float>(S);
#pragma omp parallel for schedule(dynamic, 256) if (n * S > 65536)
  for (std::int64_t i = 0; i < static_cast<std::int64_t>(n); ++i) {
    const double cr = pixels[i] % retina.width, rr = pixels[i] / retina.width;
    float acc[3] = {0, 0, 0};
    for (size_t s = 0; s < S; ++s) {
      float transmit = 1.f;
      for (size_t k = 0; k < P && transmit > 1e-5f; ++k) {
        const PreparedPlane& pl = planes[k];
        double c, r;
        if (!maps[s * P + k].map(cr, rr, &c, &r)) continue;
        const BilinearTap t = bilinear_tap(c, r, pl.sampling.width, pl.sampling.height);
        if (t.index < 0) continue;
        const float a = pl.alpha.empty() ? 1.f : sample_bilinear(pl.alpha.data(), t);
        if (a <= 0.f) continue;
        for (int ch = 0; ch < channels; ++ch) acc[ch] += transmit * a * sample_bilinear(pl.color[ch].data(), t);
        transmit *= 1.f - a;
      }
    }
    for (int ch = 0; ch < channels; ++ch) out[ch * n + i] = std::min(1.f, acc[ch] * sw);
  }
}

Status render_scene_targets_fast(const Scene& scene, std::pair<double, double> default_fov, const std::vector<View>& views,
                                 const optics::ImageSampling& retina, const std::vector<std::int32_t>& pixels, int channels,
                                 std::vector<float>& targets) {
  // The per-plane blur, warp and compositing live in FastTargetRenderer, which streams re-render
  // only what changed with the same code.
  FRO_ASSIGN_OR_RETURN(targets, FastTargetRenderer::render_once(scene, FastTargetGeometry{default_fov, views, retina, pixels}, channels));
  return Status::Ok();
}

Status check_layers(const std::vector<cv::Mat>& layers, const optics::LayerStack& stack, const char* what) {
  if (layers.size() != stack.layers.size())
    return InvalidArgument(std::string(what) + ": " + std::to_string(layers.size()) + " layer images for " +
                           std::to_string(stack.layers.size()) + " layers");
  for (size_t j = 0; j < layers.size(); ++j) {
    const auto& s = stack.layers[j].sampling;
    const cv::Mat& m = layers[j];
    if (m.type() != CV_32FC1 && m.type() != CV_32FC3)
      return InvalidArgument(std::string(what) + ": layer " + std::to_string(j) + " must be CV_32FC1 or CV_32FC3");
    if (m.cols != s.width || m.rows != s.height)
      return InvalidArgument(std::string(what) + ": layer " + std::to_string(j) + " is " + std::to_string(m.cols) + "x" +
                             std::to_string(m.rows) + ", its sampling says " + std::to_string(s.width) + "x" +
                             std::to_string(s.height));
    if (m.channels() != layers[0].channels())
      return InvalidArgument(std::string(what) + ": layers mix grey and colour images");
  }
  return Status::Ok();
}

void pack_channel(const std::vector<cv::Mat>& layers, int channel, const optics::LayerStack& stack, float* x) {
  std::int64_t off = 0;
  for (size_t j = 0; j < layers.size(); ++j) {
    const cv::Mat& m = layers[j];
    const int nc = m.channels();
    const int c = std::min(channel, nc - 1);
    for (int r = 0; r < m.rows; ++r) {
      const float* row = m.ptr<float>(r);
      for (int k = 0; k < m.cols; ++k) x[off + static_cast<std::int64_t>(r) * m.cols + k] = row[k * nc + c];
    }
    off += stack.layers[j].sampling.pixel_count();
  }
}

void unpack_channel(const float* x, int channel, const optics::LayerStack& stack, std::vector<cv::Mat>& layers) {
  std::int64_t off = 0;
  for (size_t j = 0; j < layers.size(); ++j) {
    cv::Mat& m = layers[j];
    const int nc = m.channels();
    for (int r = 0; r < m.rows; ++r) {
      float* row = m.ptr<float>(r);
      for (int k = 0; k < m.cols; ++k) row[k * nc + channel] = x[off + static_cast<std::int64_t>(r) * m.cols + k];
    }
    off += stack.layers[j].sampling.pixel_count();
  }
}

}  // namespace detail

Result<cv::Mat> render_retina(const std::vector<cv::Mat>& layers, const optics::LayerStack& stack,
                              const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d,
                              const optics::ImageSampling& retina, int pupil_samples) {
  FRO_RETURN_IF_ERROR(optics::validate(stack));
  FRO_RETURN_IF_ERROR(optics::validate(eye));
  FRO_RETURN_IF_ERROR(optics::validate(gaze));
  FRO_RETURN_IF_ERROR(optics::validate(retina, "retina"));
  if (!std::isfinite(focus_d) || focus_d < 0) return InvalidArgument("focus_d must be finite and >= 0, got " + std::to_string(focus_d));
  if (pupil_samples < 1 || pupil_samples > 64) return InvalidArgument("pupil_samples must be in [1, 64], got " + std::to_string(pupil_samples));
  FRO_RETURN_IF_ERROR(detail::check_layers(layers, stack, "render_retina"));
  if (retina.pixel_count() > (std::int64_t{1} << 28)) return ResourceExhausted("render_retina: retina over 2^28 pixels");
  ModelSetup setup;
  setup.stack = stack;
  setup.retina = retina;
  setup.views = {eye_view(eye, gaze, focus_d, pupil_samples)};
  setup.precompute_budget_bytes = 0;  // one product: trace on the fly
  FRO_ASSIGN_OR_RETURN(auto model, make_forward_model(ModelKind::kExact, setup));
  const int channels = layers[0].channels();
  std::vector<float> x(static_cast<size_t>(model->cols())), planar(static_cast<size_t>(model->rows()) * channels);
  for (int c = 0; c < channels; ++c) {
    detail::pack_channel(layers, c, stack, x.data());
    model->apply(x.data(), planar.data() + static_cast<size_t>(c) * model->rows());
  }
  return detail::planar_to_image(planar, retina, channels);
}

Result<cv::Mat> render_target_view(const Scene& scene, std::pair<double, double> default_fov_deg, const View& view,
                                   const optics::ImageSampling& retina) {
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(optics::validate(retina, "retina"));
  if (retina.pixel_count() > (std::int64_t{1} << 28)) return ResourceExhausted("render_target: retina over 2^28 pixels");
  return detail::render_target_image(detail::prepare_scene(scene, default_fov_deg, scene.channels()), view, retina);
}

Result<cv::Mat> render_target(const Scene& scene, std::pair<double, double> default_fov_deg,
                              const optics::ViewerModel& eye, const optics::Gaze& gaze, double focus_d,
                              const optics::ImageSampling& retina, int pupil_samples) {
  FRO_RETURN_IF_ERROR(optics::validate(eye));
  FRO_RETURN_IF_ERROR(optics::validate(gaze));
  if (!std::isfinite(focus_d) || focus_d < 0) return InvalidArgument("focus_d must be finite and >= 0, got " + std::to_string(focus_d));
  if (pupil_samples < 1 || pupil_samples > 64) return InvalidArgument("pupil_samples must be in [1, 64], got " + std::to_string(pupil_samples));
  return render_target_view(scene, default_fov_deg, eye_view(eye, gaze, focus_d, pupil_samples), retina);
}

}  // namespace fro::solver
