#include "solver/metrics.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "solver/render.h"
#include "solver/targets.h"

namespace fro::solver {

double psnr_from_mse(double mse) { return mse <= 1e-10 ? 99.0 : std::min(99.0, 10.0 * std::log10(1.0 / mse)); }

namespace {

// The SSIM map of one channel (Wang et al. 2004: Gaussian window 11x11, sigma 1.5, K1 0.01,
// K2 0.03), on 0-255 data as OpenCV's quality module expects.
cv::Mat ssim_map(const cv::Mat& a01, const cv::Mat& b01) {
  cv::Mat a, b;
  a01.convertTo(a, CV_32F, 255.0);
  b01.convertTo(b, CV_32F, 255.0);
  const double C1 = (0.01 * 255) * (0.01 * 255), C2 = (0.03 * 255) * (0.03 * 255);
  const cv::Size win(11, 11);
  cv::Mat mu_a, mu_b, aa, bb, ab;
  cv::GaussianBlur(a, mu_a, win, 1.5, 1.5, cv::BORDER_REFLECT);
  cv::GaussianBlur(b, mu_b, win, 1.5, 1.5, cv::BORDER_REFLECT);
  cv::GaussianBlur(a.mul(a), aa, win, 1.5, 1.5, cv::BORDER_REFLECT);
  cv::GaussianBlur(b.mul(b), bb, win, 1.5, 1.5, cv::BORDER_REFLECT);
  cv::GaussianBlur(a.mul(b), ab, win, 1.5, 1.5, cv::BORDER_REFLECT);
  cv::Mat mu_aa = mu_a.mul(mu_a), mu_bb = mu_b.mul(mu_b), mu_ab = mu_a.mul(mu_b);
  cv::Mat s_aa = aa - mu_aa, s_bb = bb - mu_bb, s_ab = ab - mu_ab;
  cv::Mat num = (2 * mu_ab + C1).mul(2 * s_ab + C2);
  cv::Mat den = (mu_aa + mu_bb + C1).mul(s_aa + s_bb + C2);
  cv::Mat out;
  cv::divide(num, den, out);
  return out;
}

}  // namespace

Result<ImageErrors> compare_retinal(const cv::Mat& perceived, const cv::Mat& target, const optics::ImageSampling& retina,
                                    const WeightParams& params) {
  FRO_RETURN_IF_ERROR(optics::validate(retina, "retina"));
  FRO_RETURN_IF_ERROR(validate(params));
  if (perceived.size() != target.size() || perceived.type() != target.type())
    return InvalidArgument("compare_retinal: perceived and target images differ in size or type");
  if (perceived.type() != CV_32FC1 && perceived.type() != CV_32FC3)
    return InvalidArgument("compare_retinal: images must be CV_32FC1 or CV_32FC3");
  if (perceived.cols != retina.width || perceived.rows != retina.height)
    return InvalidArgument("compare_retinal: images are not sized as the retina");
  const std::vector<float> acuity = retinal_weights(retina, WeightKind::kAcuity, params);
  const int nc = perceived.channels();
  std::vector<cv::Mat> pc, tc;
  cv::split(perceived, pc);
  cv::split(target, tc);
  ImageErrors e;
  double w_all = 0, w_central = 0, se = 0, wse = 0, wse_c = 0, ss = 0, wss = 0;
  std::vector<cv::Mat> maps;
  for (int c = 0; c < nc; ++c) maps.push_back(ssim_map(pc[c], tc[c]));
  for (int r = 0; r < retina.height; ++r)
    for (int col = 0; col < retina.width; ++col) {
      const size_t i = static_cast<size_t>(r) * retina.width + col;
      const double w = acuity[i];
      const bool central = retinal_eccentricity_deg(retina, col, r) <= params.fovea_half_angle_deg;
      double d2 = 0, s = 0;
      for (int c = 0; c < nc; ++c) {
        const double d = static_cast<double>(pc[c].at<float>(r, col)) - tc[c].at<float>(r, col);
        d2 += d * d;
        s += maps[c].at<float>(r, col);
      }
      d2 /= nc;
      s /= nc;
      se += d2;
      wse += w * d2;
      w_all += w;
      if (central) wse_c += w * d2, w_central += w;
      ss += s;
      wss += w * s;
    }
  const double n = static_cast<double>(retina.pixel_count());
  e.mse = se / n;
  e.acuity_mse = wse / w_all;
  // A retina coarser than the fovea may hold no central pixel: fall back to the whole image.
  e.acuity_mse_central = w_central > 0 ? wse_c / w_central : e.acuity_mse;
  e.ssim = ss / n;
  e.fssim = wss / w_all;
  return e;
}

Result<MetricsReport> evaluate_layers(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                      int pupil_samples) {
  FRO_RETURN_IF_ERROR(validate(spec));
  FRO_RETURN_IF_ERROR(validate(scene));
  FRO_RETURN_IF_ERROR(detail::check_layers(layers, spec.stack, "evaluate_layers"));
  MetricsReport rep;
  rep.focal_depths_d = resolve_focal_depths(spec, &scene);
  rep.pupil_samples = pupil_samples;
  const int channels = scene.channels();
  // Compare like with like: a grey scene against the grey mean of colour layers, and vice versa.
  std::vector<cv::Mat> lay;
  for (const auto& l : layers) {
    cv::Mat m = l;
    if (l.channels() == 3 && channels == 1) cv::cvtColor(l, m, cv::COLOR_BGR2GRAY);
    if (l.channels() == 1 && channels == 3) cv::merge(std::vector<cv::Mat>{l, l, l}, m);
    lay.push_back(m);
  }
  // The scene's planes are split once for every view's target (render_retina below checks the eye
  // state that the target's view is built from).
  const detail::PreparedScene prepared = detail::prepare_scene(scene, detail::rig_fov(spec.stack), channels);
  double worst = 1e300, mean = 0, worst_c = 1e300, mean_c = 0;
  for (const auto& g : spec.gazes) {
    ImageErrors acc;
    for (double f : rep.focal_depths_d) {
      FRO_ASSIGN_OR_RETURN(cv::Mat perceived, render_retina(lay, spec.stack, spec.eye, g, f, spec.retina, pupil_samples));
      const cv::Mat target = detail::render_target_image(prepared, eye_view(spec.eye, g, f, pupil_samples), spec.retina);
      FRO_ASSIGN_OR_RETURN(ImageErrors e, compare_retinal(perceived, target, spec.retina, spec.weight_params));
      acc.mse += e.mse;
      acc.acuity_mse += e.acuity_mse;
      acc.acuity_mse_central += e.acuity_mse_central;
      acc.ssim += e.ssim;
      acc.fssim += e.fssim;
    }
    const double n = static_cast<double>(rep.focal_depths_d.size());
    GazeMetrics gm;
    gm.gaze = g;
    gm.psnr_db = psnr_from_mse(acc.mse / n);
    gm.fpsnr_db = psnr_from_mse(acc.acuity_mse / n);
    gm.fpsnr_central_db = psnr_from_mse(acc.acuity_mse_central / n);
    gm.ssim = acc.ssim / n;
    gm.fssim = acc.fssim / n;
    rep.per_gaze.push_back(gm);
    worst = std::min(worst, gm.fpsnr_db);
    worst_c = std::min(worst_c, gm.fpsnr_central_db);
    mean += gm.fpsnr_db;
    mean_c += gm.fpsnr_central_db;
  }
  rep.worst_gaze_fpsnr_db = worst;
  rep.mean_fpsnr_db = mean / static_cast<double>(spec.gazes.size());
  rep.worst_gaze_fpsnr_central_db = worst_c;
  rep.mean_fpsnr_central_db = mean_c / static_cast<double>(spec.gazes.size());
  return rep;
}

}  // namespace fro::solver
