// Image quality of perceived retinal images against their targets (optics.md "Metrics"): PSNR,
// F_PSNR (acuity-weighted MSE), over the whole image and the central 8 degrees, SSIM and F_SSIM
// (acuity-weighted mean of the SSIM map). Peak 1.0 (linear light in [0, 1]).
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "optics/sampling.h"
#include "solver/problem.h"
#include "solver/scene.h"

namespace fro::solver {

struct ImageErrors {
  double mse = 0;               // plain, whole image
  double acuity_mse = 0;        // acuity-weighted, whole image
  double acuity_mse_central = 0;// acuity-weighted, eccentricity <= central half-angle
  double ssim = 0;              // mean SSIM map (Gaussian 11x11, sigma 1.5, on 0-255 data)
  double fssim = 0;             // acuity-weighted mean of the SSIM map
};
// Both images the same size and type, CV_32FC1 or CV_32FC3, sized as `retina`.
Result<ImageErrors> compare_retinal(const cv::Mat& perceived, const cv::Mat& target, const optics::ImageSampling& retina,
                                    const WeightParams& params = {});

// 10 log10(1 / mse); 99 dB caps a perfect match.
double psnr_from_mse(double mse);

struct GazeMetrics {
  optics::Gaze gaze;
  // Errors averaged over the focal set, then turned into dB.
  double psnr_db = 0, fpsnr_db = 0, fpsnr_central_db = 0, ssim = 0, fssim = 0;
};
struct MetricsReport {
  std::vector<GazeMetrics> per_gaze;
  std::vector<double> focal_depths_d;
  int pupil_samples = 11;
  double worst_gaze_fpsnr_db = 0, mean_fpsnr_db = 0;
  double worst_gaze_fpsnr_central_db = 0, mean_fpsnr_central_db = 0;
};
// Renders perceived and target images with the exact rays at `pupil_samples` per side for every gaze
// of spec and every focal depth (resolve_focal_depths), and compares them.
Result<MetricsReport> evaluate_layers(const std::vector<cv::Mat>& layers, const Scene& scene, const ProblemSpec& spec,
                                      int pupil_samples = 11);

}  // namespace fro::solver
