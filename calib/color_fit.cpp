#include "calib/color_fit.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <memory>

#include <ceres/ceres.h>

namespace fro::calib {

namespace {

// Panel coordinates enter the problem centred on k and divided by this, so the homography's entries
// stay of similar size.
constexpr double kNorm = 100.0;

struct DotResidual {
  double nx, ny, qx, qy;
  template <typename T>
  bool operator()(const T* H, const T* A, const T* C, T* r) const {
    const T x = C[0] * nx + C[2] / kNorm, y = C[1] * ny + C[3] / kNorm;
    const T ax = A[0] * x + A[1] * y + A[2], ay = A[3] * x + A[4] * y + A[5];
    const T w = H[6] * ax + H[7] * ay + 1.0;
    r[0] = (H[0] * ax + H[1] * ay + H[2]) / w - qx;
    r[1] = (H[3] * ax + H[4] * ay + H[5]) / w - qy;
    return true;
  }
};

struct Params {
  std::array<double, 8> H{};
  std::vector<std::array<double, 6>> A;                 // per layer
  std::vector<std::array<std::array<double, 4>, 3>> C;  // per layer and channel: mx, my, tx, ty
};

cv::Point2d centre_of(cv::Size s) { return {(s.width - 1) / 2.0, (s.height - 1) / 2.0}; }

struct Built {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<ceres::ResidualBlockId> ids;  // per used observation
};

Built build(const std::vector<DotObservation>& obs, const std::vector<bool>& use, const std::vector<cv::Size>& sizes,
            Params& p, const ColorFitOptions& o) {
  Built b;
  ceres::Problem::Options po;
  b.problem = std::make_unique<ceres::Problem>(po);
  for (size_t i = 0; i < obs.size(); ++i) {
    if (!use[i]) continue;
    const DotObservation& d = obs[i];
    const cv::Point2d k = centre_of(sizes[static_cast<size_t>(d.layer)]);
    auto* cost = new ceres::AutoDiffCostFunction<DotResidual, 2, 8, 6, 4>(
        new DotResidual{(d.panel.x - k.x) / kNorm, (d.panel.y - k.y) / kNorm, d.camera.x, d.camera.y});
    b.ids.push_back(b.problem->AddResidualBlock(cost, new ceres::CauchyLoss(o.robust_scale_camera_px), p.H.data(),
                                                p.A[static_cast<size_t>(d.layer)].data(),
                                                p.C[static_cast<size_t>(d.layer)][static_cast<size_t>(d.channel)].data()));
  }
  // The gauge: layer 0's registration and every reference channel are the identity by definition.
  for (size_t j = 0; j < p.A.size(); ++j) {
    if (j == 0 && b.problem->HasParameterBlock(p.A[0].data())) b.problem->SetParameterBlockConstant(p.A[0].data());
    double* ref = p.C[j][static_cast<size_t>(o.reference_channel)].data();
    if (b.problem->HasParameterBlock(ref)) b.problem->SetParameterBlockConstant(ref);
  }
  return b;
}

ceres::Solver::Summary solve(ceres::Problem& problem, const ColorFitOptions& o) {
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = 1e-12;
  so.parameter_tolerance = 1e-12;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  return summary;
}

cv::Point2d predict(const Params& p, const DotObservation& d, cv::Size size) {
  const cv::Point2d k = centre_of(size);
  DotResidual f{(d.panel.x - k.x) / kNorm, (d.panel.y - k.y) / kNorm, 0, 0};
  double r[2];
  f(p.H.data(), p.A[static_cast<size_t>(d.layer)].data(), p.C[static_cast<size_t>(d.layer)][static_cast<size_t>(d.channel)].data(), r);
  return {r[0], r[1]};
}

}  // namespace

Status validate(const ColorFitOptions& o) {
  if (o.reference_channel < 0 || o.reference_channel > 2)
    return InvalidArgument("colour fit: reference_channel must be 0 (r), 1 (g) or 2 (b), got " + std::to_string(o.reference_channel));
  if (!(o.robust_scale_camera_px > 0 && std::isfinite(o.robust_scale_camera_px)))
    return InvalidArgument("colour fit: robust_scale_camera_px must be > 0");
  if (!(o.outlier_threshold_camera_px > 0 && std::isfinite(o.outlier_threshold_camera_px)))
    return InvalidArgument("colour fit: outlier_threshold_camera_px must be > 0");
  if (o.max_iterations < 1) return InvalidArgument("colour fit: max_iterations must be >= 1");
  return Status::Ok();
}

Result<ColorFitReport> fit_color(const std::vector<DotObservation>& obs, const std::vector<cv::Size>& sizes,
                                 const ColorFitOptions& o) {
  FRO_RETURN_IF_ERROR(validate(o));
  const int layers = static_cast<int>(sizes.size());
  if (layers < 1) return InvalidArgument("colour fit: no layers");
  std::vector<std::array<int, 3>> counts(static_cast<size_t>(layers), {0, 0, 0});
  for (const DotObservation& d : obs) {
    if (d.layer < 0 || d.layer >= layers || d.channel < 0 || d.channel > 2)
      return InvalidArgument("colour fit: observation of layer " + std::to_string(d.layer) + " channel " +
                             std::to_string(d.channel) + " is out of range");
    for (double v : {d.panel.x, d.panel.y, d.camera.x, d.camera.y})
      if (!std::isfinite(v)) return InvalidArgument("colour fit: an observation holds a non-finite coordinate");
    ++counts[static_cast<size_t>(d.layer)][static_cast<size_t>(d.channel)];
  }
  constexpr int kMinDots = 8;
  for (int j = 0; j < layers; ++j)
    for (int c = 0; c < 3; ++c)
      if (counts[static_cast<size_t>(j)][static_cast<size_t>(c)] < kMinDots)
        return FailedPrecondition("colour fit: layer " + std::to_string(j) + " channel " + kChannelNames[static_cast<size_t>(c)] +
                                  " has " + std::to_string(counts[static_cast<size_t>(j)][static_cast<size_t>(c)]) +
                                  " dots, the fit needs at least " + std::to_string(kMinDots));

  // Start: the homography of layer 0's reference dots; every registration and channel the identity.
  Params p;
  p.A.assign(static_cast<size_t>(layers), {1, 0, 0, 0, 1, 0});
  p.C.assign(static_cast<size_t>(layers), {std::array<double, 4>{1, 1, 0, 0}, {1, 1, 0, 0}, {1, 1, 0, 0}});
  {
    std::vector<cv::Point2d> src, dst;
    const cv::Point2d k = centre_of(sizes[0]);
    for (const DotObservation& d : obs)
      if (d.layer == 0 && d.channel == o.reference_channel) src.push_back((d.panel - k) / kNorm), dst.push_back(d.camera);
    // An affine start (least squares); Ceres adds the perspective terms and the robust loss.
    if (src.size() < 3) return FailedPrecondition("colour fit: layer 0 has fewer than 3 reference dots");
    cv::Mat X(static_cast<int>(src.size()), 3, CV_64F), Y(static_cast<int>(src.size()), 2, CV_64F);
    for (size_t i = 0; i < src.size(); ++i) {
      const int r = static_cast<int>(i);
      X.at<double>(r, 0) = src[i].x, X.at<double>(r, 1) = src[i].y, X.at<double>(r, 2) = 1;
      Y.at<double>(r, 0) = dst[i].x, Y.at<double>(r, 1) = dst[i].y;
    }
    cv::Mat sol;
    if (!cv::solve(X, Y, sol, cv::DECOMP_SVD))
      return FailedPrecondition("colour fit: the reference dots of layer 0 fit no mapping (collinear?)");
    cv::Mat H = (cv::Mat_<double>(3, 3) << sol.at<double>(0, 0), sol.at<double>(1, 0), sol.at<double>(2, 0),
                 sol.at<double>(0, 1), sol.at<double>(1, 1), sol.at<double>(2, 1), 0, 0, 1);
    for (int i = 0; i < 8; ++i) p.H[static_cast<size_t>(i)] = H.at<double>(i / 3, i % 3);
  }

  // Stage 1, every observation under the robust loss; stage 2 without the outliers it reveals.
  std::vector<bool> use(obs.size(), true);
  Built stage1 = build(obs, use, sizes, p, o);
  ceres::Solver::Summary s1 = solve(*stage1.problem, o);
  if (!s1.IsSolutionUsable()) return InternalError("colour fit: Ceres found no usable solution: " + s1.message);
  int outliers = 0;
  for (size_t i = 0; i < obs.size(); ++i) {
    const cv::Point2d e = predict(p, obs[i], sizes[static_cast<size_t>(obs[i].layer)]) - obs[i].camera;
    if (std::hypot(e.x, e.y) > o.outlier_threshold_camera_px) use[i] = false, ++outliers;
  }
  Built stage2 = build(obs, use, sizes, p, o);
  ceres::Solver::Summary s2 = solve(*stage2.problem, o);
  if (!s2.IsSolutionUsable()) return InternalError("colour fit: Ceres found no usable solution: " + s2.message);

  ColorFitReport rep;
  rep.observations = static_cast<int>(obs.size());
  rep.outliers = outliers;
  rep.iterations = static_cast<int>(s1.iterations.size() + s2.iterations.size());
  rep.converged = s2.termination_type == ceres::CONVERGENCE;
  // The mapping's scale at the panel centre: camera pixels per panel pixel.
  {
    DotObservation c0{0, o.reference_channel, 0, centre_of(sizes[0]), {}};
    DotObservation cx = c0, cy = c0;
    cx.panel.x += 1;
    cy.panel.y += 1;
    Params id = p;
    for (auto& a : id.C[0]) a = {1, 1, 0, 0};
    const cv::Point2d q0 = predict(id, c0, sizes[0]), qx = predict(id, cx, sizes[0]), qy = predict(id, cy, sizes[0]);
    const cv::Point2d ex = qx - q0, ey = qy - q0;
    rep.camera_px_per_panel_px = std::sqrt(std::abs(ex.x * ey.y - ex.y * ey.x));
  }
  const double to_panel = 1.0 / rep.camera_px_per_panel_px;

  double sum_sq = 0;
  int n_in = 0;
  for (size_t i = 0; i < obs.size(); ++i) {
    if (!use[i]) continue;
    const cv::Point2d e = predict(p, obs[i], sizes[static_cast<size_t>(obs[i].layer)]) - obs[i].camera;
    sum_sq += e.dot(e);
    ++n_in;
  }
  rep.residual_rms_after_px = std::sqrt(sum_sq / std::max(1, n_in)) * to_panel;
  {
    // Before: the same dot in a channel and in its layer's reference, no correction.
    std::map<std::pair<int, int>, cv::Point2d> reference;
    for (const DotObservation& d : obs)
      if (d.channel == o.reference_channel) reference[{d.layer, d.dot}] = d.camera;
    double s = 0;
    int n = 0;
    for (const DotObservation& d : obs) {
      if (d.channel == o.reference_channel) continue;
      auto it = reference.find({d.layer, d.dot});
      if (it == reference.end()) continue;
      const cv::Point2d e = d.camera - it->second;
      if (std::hypot(e.x, e.y) > 20 * rep.camera_px_per_panel_px) continue;  // a mismatch, not a fringe
      s += e.dot(e);
      ++n;
    }
    rep.residual_rms_before_px = std::sqrt(s / std::max(1, n)) * to_panel;
  }

  // Covariance of every fitted channel block, scaled by the inliers' residual variance per coordinate.
  const int params = 8 + 6 * (layers - 1) + 4 * 2 * layers;
  const double dof = std::max(1, 2 * n_in - params);
  const double sigma2 = sum_sq / dof;
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::DENSE_SVD;
  co.min_reciprocal_condition_number = 1e-14;
  ceres::Covariance covariance(co);
  std::vector<std::pair<const double*, const double*>> blocks;
  for (int j = 0; j < layers; ++j)
    for (int c = 0; c < 3; ++c)
      if (c != o.reference_channel) {
        const double* b = p.C[static_cast<size_t>(j)][static_cast<size_t>(c)].data();
        blocks.push_back({b, b});
      }
  const bool have_cov = covariance.Compute(blocks, stage2.problem.get());
  if (!have_cov) return FailedPrecondition("colour fit: the covariance is singular: the dots do not determine every channel's scale and shift");

  rep.layers.resize(static_cast<size_t>(layers));
  for (int j = 0; j < layers; ++j) {
    for (int c = 0; c < 3; ++c) {
      ChannelAlignment& a = rep.layers[static_cast<size_t>(j)].channels[static_cast<size_t>(c)];
      const auto& C = p.C[static_cast<size_t>(j)][static_cast<size_t>(c)];
      a.magnification = {C[0], C[1]};
      a.shift_px = {C[2], C[3]};
      if (c != o.reference_channel) {
        double cov[16];
        covariance.GetCovarianceBlock(C.data(), C.data(), cov);
        a.magnification_std = {std::sqrt(std::max(0.0, cov[0] * sigma2)), std::sqrt(std::max(0.0, cov[5] * sigma2))};
        a.shift_std_px = {std::sqrt(std::max(0.0, cov[10] * sigma2)), std::sqrt(std::max(0.0, cov[15] * sigma2))};
      }
      // docs/ALIGNMENT.md: s = 1 / m, o = -t / m.
      a.scale = {1.0 / C[0], 1.0 / C[1]};
      a.offset_px = {-C[2] / C[0], -C[3] / C[1]};
    }
  }
  return rep;
}

}  // namespace fro::calib
