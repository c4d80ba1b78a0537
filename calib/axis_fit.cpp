#include "calib/axis_fit.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <Eigen/Dense>
#include <ceres/ceres.h>

#include "calib/axis_model.h"

namespace fro::calib {

namespace {

using optics::deg_to_rad;

// Column of a tangent in a sampling, as a linear map col = a u + c.
struct ColumnMap {
  double a = 1, c = 0;
  explicit ColumnMap(const optics::ImageSampling& s) : a(s.width / s.tangent_span_x()), c(s.width / 2.0 - 0.5) {}
  template <typename T>
  T col(const T& u) const {
    return a * u + c;
  }
  double u(double col) const { return (col - c) / a; }
};

// Parameter block: {r [mm], theta0 [deg], delta [front px], r_b [mm]}. r_b is a nuisance: the
// parallax of the back cross in the camera goes with r d2, and d2 is known less well than the gap
// (a 0.015 D depth error moves the back cross 0.3 camera px at 15 deg), so the pointing residuals get
// their own axis distance and pin down theta0 alone; r comes from the front positions.
constexpr int kParams = 4;

struct FrontResidual {
  AxisModel model;
  double d1, d2, stage_rad, back_u, measured_col;
  ColumnMap front;
  template <typename T>
  bool operator()(const T* p, T* residual) const {
    const T r = p[0] * 1e-3;
    const T theta = stage_rad + p[1] * deg_to_rad(1.0);
    const T u1 = model == AxisModel::kTraced ? axis_model::traced_front_u(r, theta, back_u, d1, d2)
                                             : axis_model::eq1_front_u(r, theta, back_u, d1, d2);
    residual[0] = front.col(u1) + p[2] - measured_col;
    return true;
  }
};

// The camera's view of the back cross, scaled to front-layer pixels so both kinds of residual share
// one noise scale.
struct PointingResidual {
  double d2, stage_rad, back_u, measured_col, weight;
  ColumnMap camera;
  template <typename T>
  bool operator()(const T* p, T* residual) const {
    const T theta = stage_rad + p[1] * deg_to_rad(1.0);
    const T r_b = p[3] * 1e-3;
    residual[0] = weight * (camera.col(axis_model::back_camera_u(r_b, theta, back_u, d2)) - measured_col);
    return true;
  }
};

// Front pixels per camera pixel, at the centre.
double front_per_camera_px(const AxisGeometry& g) {
  return ColumnMap(g.front.sampling).a / ColumnMap(g.camera).a;
}

std::string fmt(double v, int precision = 3) {
  std::ostringstream os;
  os.precision(precision);
  os << std::fixed << v;
  return os.str();
}

// Predicted standard deviation of r (mm) for measurements at `angles` with noise `sigma` px, from the
// Jacobian of both residual kinds at the nominal parameters (numerical differences).
double predicted_axis_std_mm(const std::vector<double>& angles, const AxisGeometry& g, double r_mm, double sigma) {
  const double w = front_per_camera_px(g);
  Eigen::MatrixXd J(2 * angles.size(), kParams);
  const double steps[kParams] = {1e-3, 1e-4, 1e-3, 1e-3};
  for (size_t i = 0; i < angles.size(); ++i) {
    const double back_col = gaze_back_col(g, r_mm, angles[i]);
    for (int k = 0; k < kParams; ++k) {
      AxisParams hi{r_mm, 0, 0}, lo{r_mm, 0, 0};
      double rb_hi = r_mm, rb_lo = r_mm;
      double* fh[kParams] = {&hi.axis_distance_mm, &hi.stage_offset_deg, &hi.layer_offset_px, &rb_hi};
      double* fl[kParams] = {&lo.axis_distance_mm, &lo.stage_offset_deg, &lo.layer_offset_px, &rb_lo};
      *fh[k] += steps[k];
      *fl[k] -= steps[k];
      J(2 * i, k) = (predict_front_col(g, hi, AxisModel::kTraced, angles[i], back_col) -
                     predict_front_col(g, lo, AxisModel::kTraced, angles[i], back_col)) /
                    (2 * steps[k]);
      AxisParams phi = hi, plo = lo;
      phi.axis_distance_mm = rb_hi;
      plo.axis_distance_mm = rb_lo;
      J(2 * i + 1, k) = w *
                        (predict_back_camera_col(g, phi, angles[i], back_col) -
                         predict_back_camera_col(g, plo, angles[i], back_col)) /
                        (2 * steps[k]);
    }
  }
  Eigen::Matrix4d info = J.transpose() * J;
  Eigen::FullPivLU<Eigen::Matrix4d> lu(info);
  if (!lu.isInvertible() || lu.rcond() < 1e-15) return std::numeric_limits<double>::infinity();
  return sigma * std::sqrt(lu.inverse()(0, 0));
}

struct DistinctAngles {
  size_t count = 0;
  double max_abs = 0;
};
DistinctAngles distinct_angles(std::vector<double> angles) {
  std::sort(angles.begin(), angles.end());
  DistinctAngles d;
  for (size_t i = 0; i < angles.size(); ++i) {
    if (i == 0 || angles[i] - angles[i - 1] > 1e-6) ++d.count;
    d.max_abs = std::max(d.max_abs, std::abs(angles[i]));
  }
  return d;
}

Status check_depths(const AxisGeometry& g, const AxisFitOptions& o) {
  const double gap = g.front.depth_d - g.back.depth_d;
  if (std::abs(gap) < o.min_depth_gap_d)
    return FailedPrecondition("layers at the same depth (front " + fmt(g.front.depth_d) + " D, back " +
                              fmt(g.back.depth_d) + " D, gap under " + fmt(o.min_depth_gap_d, 2) +
                              " D): pupil swim vanishes at every angle, so the axis distance is unobservable");
  if (gap < 0)
    return InvalidArgument("front layer at " + fmt(g.front.depth_d) + " D stands behind the back layer at " +
                           fmt(g.back.depth_d) + " D: the front layer must be the nearer one (larger diopters)");
  return Status::Ok();
}

Status check_angle_count(const std::vector<double>& angles) {
  DistinctAngles d = distinct_angles(angles);
  if (d.count < 2)
    return FailedPrecondition("the axis fit needs at least 2 distinct stage angles, got " + std::to_string(d.count) +
                              (angles.empty() ? std::string() : " (at " + fmt(angles.front(), 2) + " deg)") +
                              ": one angle leaves r confounded with the layers' misregistration, and at "
                              "theta -> 0 (or d1 -> d2) its swim gives r only as 0/0");
  return Status::Ok();
}

Result<AxisFit> fit_one(const std::vector<AxisMeasurement>& ms, const AxisGeometry& g, const AxisFitOptions& o,
                        AxisModel model, std::vector<double>* residuals, double* noise_px) {
  const ColumnMap front(g.front.sampling), back(g.back.sampling), camera(g.camera);
  const double w = front_per_camera_px(g);
  double p[kParams] = {o.initial_axis_distance_mm, 0.0, 0.0, o.initial_axis_distance_mm};
  // delta's start: the mean misregistration at the nominal axis, so the solver starts near.
  {
    double sum = 0;
    for (const AxisMeasurement& m : ms)
      sum += m.front_cross_px[0] - predict_front_col(g, {p[0], 0, 0}, model, m.stage_angle_deg, m.back_cross_px[0]);
    p[2] = sum / static_cast<double>(ms.size());
  }
  ceres::Problem problem;
  for (const AxisMeasurement& m : ms) {
    const double stage_rad = deg_to_rad(m.stage_angle_deg);
    const double back_u = back.u(m.back_cross_px[0]);
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<FrontResidual, 1, kParams>(new FrontResidual{
                                 model, g.front.depth_d, g.back.depth_d, stage_rad, back_u, m.front_cross_px[0], front}),
                             nullptr, p);
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<PointingResidual, 1, kParams>(new PointingResidual{
                                 g.back.depth_d, stage_rad, back_u, m.back_seen_camera_px[0], w, camera}),
                             nullptr, p);
  }
  problem.SetParameterLowerBound(p, 0, 0.0);
  problem.SetParameterLowerBound(p, 3, 0.0);
  // The layers must stay in front of the turned pupil: r < 1 / d1.
  problem.SetParameterUpperBound(p, 0, 0.999e3 / std::max(g.front.depth_d, 1e-3));
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = 1e-14;
  so.parameter_tolerance = 1e-14;
  so.gradient_tolerance = 1e-16;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  if (!summary.IsSolutionUsable())
    return InternalError("axis fit (" + std::string(model == AxisModel::kTraced ? "traced" : "eq1") +
                         "): Ceres found no usable solution: " + summary.message);

  // Residuals of the front positions (what the report shows) and the noise over both kinds.
  std::vector<double> all;
  problem.Evaluate(ceres::Problem::EvaluateOptions(), nullptr, &all, nullptr, nullptr);
  residuals->clear();
  double sum_sq = 0, max_abs = 0, sum_sq_all = 0;
  for (size_t i = 0; i < all.size(); ++i) {
    sum_sq_all += all[i] * all[i];
    if (i % 2 == 0) {
      residuals->push_back(all[i]);
      sum_sq += all[i] * all[i];
      max_abs = std::max(max_abs, std::abs(all[i]));
    }
  }
  const int dof = static_cast<int>(all.size()) - kParams;
  // The noise the covariance is scaled by. With no redundancy (dof = 0) fall back to the assumed noise.
  const double sigma = dof > 0 ? std::sqrt(sum_sq_all / dof) : o.expected_noise_px;
  *noise_px = sigma;

  AxisFit fit;
  fit.model = model == AxisModel::kTraced ? "traced" : "eq1";
  fit.axis_distance_mm.value = p[0];
  fit.stage_offset_deg.value = p[1];
  fit.layer_offset_px.value = p[2];
  fit.residual_rms_px = std::sqrt(sum_sq / static_cast<double>(ms.size()));
  fit.max_abs_residual_px = max_abs;
  fit.iterations = static_cast<int>(summary.iterations.size());
  fit.converged = summary.termination_type == ceres::CONVERGENCE;

  ceres::Covariance::Options co;
  co.algorithm_type = ceres::DENSE_SVD;
  co.null_space_rank = 0;
  co.min_reciprocal_condition_number = 1e-14;
  ceres::Covariance covariance(co);
  std::vector<std::pair<const double*, const double*>> blocks = {{p, p}};
  if (!covariance.Compute(blocks, &problem))
    return FailedPrecondition("axis fit (" + fit.model +
                              "): the covariance is singular: the stage angles do not separate r from the "
                              "stage offset and the layers' misregistration");
  double cov[kParams * kParams];
  covariance.GetCovarianceBlock(p, p, cov);
  const double s2 = sigma * sigma;
  fit.axis_distance_mm.std_dev = std::sqrt(std::max(0.0, cov[0] * s2));
  fit.stage_offset_deg.std_dev = std::sqrt(std::max(0.0, cov[5] * s2));
  fit.layer_offset_px.std_dev = std::sqrt(std::max(0.0, cov[10] * s2));
  return fit;
}

}  // namespace

Status validate(const AxisGeometry& g) {
  FRO_RETURN_IF_ERROR(optics::validate(g.front.sampling, "front layer"));
  FRO_RETURN_IF_ERROR(optics::validate(g.back.sampling, "back layer"));
  FRO_RETURN_IF_ERROR(optics::validate(g.camera, "camera"));
  for (double d : {g.front.depth_d, g.back.depth_d})
    if (!std::isfinite(d) || d < 0) return InvalidArgument("layer depth must be finite and >= 0 D, got " + fmt(d));
  return Status::Ok();
}

Status validate(const AxisFitOptions& o) {
  if (!std::isfinite(o.initial_axis_distance_mm) || o.initial_axis_distance_mm <= 0 || o.initial_axis_distance_mm > 500)
    return InvalidArgument("initial_axis_distance_mm must be in (0, 500], got " + fmt(o.initial_axis_distance_mm));
  if (!std::isfinite(o.max_axis_std_mm) || o.max_axis_std_mm <= 0)
    return InvalidArgument("max_axis_std_mm must be > 0, got " + fmt(o.max_axis_std_mm));
  if (!std::isfinite(o.min_depth_gap_d) || o.min_depth_gap_d <= 0)
    return InvalidArgument("min_depth_gap_d must be > 0, got " + fmt(o.min_depth_gap_d));
  if (!std::isfinite(o.expected_noise_px) || o.expected_noise_px <= 0)
    return InvalidArgument("expected_noise_px must be > 0, got " + fmt(o.expected_noise_px));
  if (o.max_iterations < 1) return InvalidArgument("max_iterations must be >= 1, got " + std::to_string(o.max_iterations));
  return Status::Ok();
}

double predict_front_col(const AxisGeometry& g, const AxisParams& p, AxisModel model, double stage_deg,
                         double back_col) {
  const ColumnMap front(g.front.sampling), back(g.back.sampling);
  const double r = p.axis_distance_mm * 1e-3, theta = deg_to_rad(stage_deg + p.stage_offset_deg);
  const double u2 = back.u(back_col);
  const double u1 = model == AxisModel::kTraced ? axis_model::traced_front_u(r, theta, u2, g.front.depth_d, g.back.depth_d)
                                                : axis_model::eq1_front_u(r, theta, u2, g.front.depth_d, g.back.depth_d);
  return front.col(u1) + p.layer_offset_px;
}

double predict_back_camera_col(const AxisGeometry& g, const AxisParams& p, double stage_deg, double back_col) {
  const ColumnMap back(g.back.sampling), camera(g.camera);
  const double r = p.axis_distance_mm * 1e-3, theta = deg_to_rad(stage_deg + p.stage_offset_deg);
  return camera.col(axis_model::back_camera_u(r, theta, back.u(back_col), g.back.depth_d));
}

double gaze_back_col(const AxisGeometry& g, double axis_distance_mm, double stage_deg) {
  return ColumnMap(g.back.sampling).col(axis_model::gaze_back_u(axis_distance_mm * 1e-3, deg_to_rad(stage_deg), g.back.depth_d));
}

Status check_observability(const std::vector<double>& angles, const AxisGeometry& g, const AxisFitOptions& o) {
  FRO_RETURN_IF_ERROR(validate(g));
  FRO_RETURN_IF_ERROR(validate(o));
  FRO_RETURN_IF_ERROR(check_depths(g, o));
  FRO_RETURN_IF_ERROR(check_angle_count(angles));
  for (double a : angles)
    if (!std::isfinite(a) || std::abs(a) >= 60.0)
      return OutOfRange("stage angle " + fmt(a, 2) + " deg: must be finite and within +-60 deg");
  const double std_mm = predicted_axis_std_mm(angles, g, o.initial_axis_distance_mm, o.expected_noise_px);
  if (!(std_mm <= o.max_axis_std_mm)) {
    const double max_abs = distinct_angles(angles).max_abs;
    std::string advice = std::isfinite(std_mm) && max_abs > 0
                             ? "; angles up to about +-" + fmt(std::min(45.0, max_abs * std_mm / o.max_axis_std_mm), 1) +
                                   " deg would do"
                             : "";
    return FailedPrecondition("stage angles up to +-" + fmt(max_abs, 2) + " deg are too small for the noise: at " +
                              fmt(o.expected_noise_px) + " px the predicted standard deviation of r is " +
                              (std::isfinite(std_mm) ? fmt(std_mm) + " mm" : std::string("unbounded")) + " (limit " +
                              fmt(o.max_axis_std_mm) + " mm)" + advice);
  }
  return Status::Ok();
}

Result<AxisFitReport> fit_axis(const std::vector<AxisMeasurement>& ms, const AxisGeometry& g, const AxisFitOptions& o) {
  FRO_RETURN_IF_ERROR(validate(g));
  FRO_RETURN_IF_ERROR(validate(o));
  FRO_RETURN_IF_ERROR(check_depths(g, o));
  std::vector<double> angles;
  for (const AxisMeasurement& m : ms) {
    for (double v : {m.stage_angle_deg, m.back_cross_px[0], m.front_cross_px[0], m.back_seen_camera_px[0]})
      if (!std::isfinite(v)) return InvalidArgument("axis measurement at stage " + fmt(m.stage_angle_deg, 2) + " deg holds a non-finite value");
    angles.push_back(m.stage_angle_deg);
  }
  FRO_RETURN_IF_ERROR(check_angle_count(angles));

  AxisFitReport report;
  double noise_eq1 = 0;
  FRO_ASSIGN_OR_RETURN(report.traced, fit_one(ms, g, o, AxisModel::kTraced, &report.residuals_traced_px, &report.noise_px));
  FRO_ASSIGN_OR_RETURN(report.eq1, fit_one(ms, g, o, AxisModel::kEq1, &report.residuals_eq1_px, &noise_eq1));
  if (!(report.traced.axis_distance_mm.std_dev <= o.max_axis_std_mm)) {
    return FailedPrecondition("the stage angles (up to +-" + fmt(distinct_angles(angles).max_abs, 2) +
                              " deg) are too small for the noise: r = " + fmt(report.traced.axis_distance_mm.value) +
                              " mm with a standard deviation of " + fmt(report.traced.axis_distance_mm.std_dev) +
                              " mm (limit " + fmt(o.max_axis_std_mm) + " mm) at a measured noise of " +
                              fmt(report.noise_px) + " px");
  }
  return report;
}

}  // namespace fro::calib
