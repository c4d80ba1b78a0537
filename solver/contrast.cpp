#include "solver/contrast.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "solver/render.h"
#include "solver/targets.h"

namespace fro::solver {

Status validate(const ContrastOptions& o) {
  if (!std::isfinite(o.focus_min_d) || !std::isfinite(o.focus_max_d) || o.focus_min_d < 0 || o.focus_max_d < o.focus_min_d)
    return InvalidArgument("contrast: focus range must satisfy 0 <= min <= max, got [" + std::to_string(o.focus_min_d) + ", " +
                           std::to_string(o.focus_max_d) + "]");
  if (!(o.focus_step_d > 0) || (o.focus_max_d - o.focus_min_d) / o.focus_step_d > 2000)
    return InvalidArgument("contrast: focus_step_d must be > 0 and give at most 2000 steps");
  if (!(o.band_min_cpd >= 0) || !(o.band_max_cpd > o.band_min_cpd) || !std::isfinite(o.band_max_cpd))
    return InvalidArgument("contrast: band must satisfy 0 <= min < max cpd");
  if (!(o.window_deg > 0 && o.window_deg < 90)) return InvalidArgument("contrast: window_deg must be in (0, 90)");
  if (o.pupil_samples < 1 || o.pupil_samples > 64) return InvalidArgument("contrast: pupil_samples must be in [1, 64]");
  if (!std::isnan(o.target_depth_d) && !(std::isfinite(o.target_depth_d) && o.target_depth_d >= 0))
    return InvalidArgument("contrast: target_depth_d must be >= 0 (or NaN for the scene's nearest plane)");
  return Status::Ok();
}

namespace {

// Sum of Fourier magnitudes of the (mean-removed, Hann-windowed) grey image in the band.
double band_amplitude(const cv::Mat& img, double window_deg, double fmin, double fmax) {
  cv::Mat grey;
  if (img.channels() == 3) cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  else grey = img.clone();
  grey -= cv::mean(grey)[0];
  cv::Mat hann;
  cv::createHanningWindow(hann, grey.size(), CV_32F);
  grey = grey.mul(hann);
  cv::Mat spec;
  cv::dft(grey, spec, cv::DFT_COMPLEX_OUTPUT);
  const int W = spec.cols, H = spec.rows;
  double acc = 0;
  for (int r = 0; r < H; ++r) {
    const int ky = r <= H / 2 ? r : r - H;
    for (int c = 0; c < W; ++c) {
      const int kx = c <= W / 2 ? c : c - W;
      // Bin k of an image spanning window_deg is k / window_deg cycles per degree.
      const double f = std::hypot(kx / window_deg, ky / window_deg);
      if (f < fmin || f > fmax) continue;
      const cv::Vec2f z = spec.at<cv::Vec2f>(r, c);
      acc += std::hypot(z[0], z[1]);
    }
  }
  return acc;
}

}  // namespace

Result<ContrastCurve> contrast_curve(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                     const optics::Gaze& gaze, const ContrastOptions& o) {
  FRO_RETURN_IF_ERROR(validate(o));
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(optics::validate(gaze));
  FRO_RETURN_IF_ERROR(detail::check_layers(layers, spec.stack, "contrast"));
  ContrastCurve curve;
  curve.gaze = gaze;
  curve.target_depth_d = std::isnan(o.target_depth_d) ? scene.depths_d().back() : o.target_depth_d;
  // The central window at the retina's own pixel pitch.
  const int n = std::max(8, static_cast<int>(std::lround(o.window_deg / spec.retina.pitch_x_deg())));
  const optics::ImageSampling window{n, n, o.window_deg, o.window_deg};
  const double nyquist_cpd = (n / 2) / o.window_deg;
  if (o.band_min_cpd > nyquist_cpd)
    return InvalidArgument("contrast: band " + std::to_string(o.band_min_cpd) + "-" + std::to_string(o.band_max_cpd) +
                           " cpd lies above the retina's Nyquist frequency of " + std::to_string(nyquist_cpd) +
                           " cpd (retina pitch " + std::to_string(spec.retina.pitch_x_deg()) + " deg)");
  const auto fov = detail::rig_fov(spec.stack);
  FRO_ASSIGN_OR_RETURN(cv::Mat target, render_target(scene, fov, spec.eye, gaze, curve.target_depth_d, window, o.pupil_samples));
  const double ref = band_amplitude(target, o.window_deg, o.band_min_cpd, o.band_max_cpd);
  if (!(ref > 0))
    return FailedPrecondition("contrast: the in-focus target has no amplitude in the band " + std::to_string(o.band_min_cpd) +
                              "-" + std::to_string(o.band_max_cpd) + " cpd (a flat picture?)");
  const int steps = static_cast<int>(std::floor((o.focus_max_d - o.focus_min_d) / o.focus_step_d + 1e-9)) + 1;
  for (int i = 0; i < steps; ++i) {
    const double f = o.focus_min_d + i * o.focus_step_d;
    FRO_ASSIGN_OR_RETURN(cv::Mat perceived, render_retina(layers, spec.stack, spec.eye, gaze, f, window, o.pupil_samples));
    curve.focus_d.push_back(f);
    curve.ratio.push_back(band_amplitude(perceived, o.window_deg, o.band_min_cpd, o.band_max_cpd) / ref);
  }
  const size_t k = static_cast<size_t>(std::max_element(curve.ratio.begin(), curve.ratio.end()) - curve.ratio.begin());
  curve.peak_d = curve.focus_d[k];
  curve.peak_ratio = curve.ratio[k];
  if (k > 0 && k + 1 < curve.ratio.size()) {
    const double a = curve.ratio[k - 1], b = curve.ratio[k], c = curve.ratio[k + 1];
    const double den = a - 2 * b + c;
    if (den < 0) curve.peak_d += 0.5 * (a - c) / den * o.focus_step_d;
  }
  return curve;
}

}  // namespace fro::solver
