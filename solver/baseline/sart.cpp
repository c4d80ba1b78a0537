#include "solver/baseline/sart.h"

#include <chrono>
#include <cmath>
#include <string>

#include <Eigen/SparseCore>

namespace fro::solver::baseline {
namespace {

// Eigen parallelises row-major sparse * dense products when the translation unit is built with
// OpenMP. The baseline is the paper's single-threaded run, so pin it to one thread while it runs.
class SingleThreadedEigen {
 public:
  SingleThreadedEigen() : saved_(Eigen::nbThreads()) { Eigen::setNbThreads(1); }
  ~SingleThreadedEigen() { Eigen::setNbThreads(saved_); }
  SingleThreadedEigen(const SingleThreadedEigen&) = delete;
  SingleThreadedEigen& operator=(const SingleThreadedEigen&) = delete;

 private:
  int saved_;
};

}  // namespace

Status validate(const SartOptions& o) {
  if (o.iterations < 0) return InvalidArgument("iterations must be >= 0, got " + std::to_string(o.iterations));
  if (!(o.relaxation > 0 && o.relaxation < 2)) return InvalidArgument("relaxation must be in (0, 2), got " + std::to_string(o.relaxation));
  if (!std::isfinite(o.lower) || !std::isfinite(o.upper) || !(o.lower < o.upper))
    return InvalidArgument("bounds: need finite lower < upper, got [" + std::to_string(o.lower) + ", " + std::to_string(o.upper) + "]");
  return Status::Ok();
}

template <typename Scalar>
Result<SartSummary<Scalar>> sart_solve(const AssembledProjection<Scalar>& projection,
                                       const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& b, const SartOptions& options,
                                       Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* l) {
  using Vec = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  FRO_RETURN_IF_ERROR(validate(options));
  const auto& P = projection.matrix;
  if (l == nullptr) return InvalidArgument("l: null");
  if (b.size() != P.rows()) return InvalidArgument("b: expected " + std::to_string(P.rows()) + " rows, got " + std::to_string(b.size()));
  if (l->size() != P.cols()) return InvalidArgument("l: expected " + std::to_string(P.cols()) + " unknowns, got " + std::to_string(l->size()));
  if (static_cast<Eigen::Index>(projection.row_weights.size()) != P.rows()) return InvalidArgument("projection: row_weights size differs from rows");

  SingleThreadedEigen single_thread;
  const auto t0 = std::chrono::steady_clock::now();
  const Eigen::Map<const Vec> w(projection.row_weights.data(), P.rows());
  // M and D, with zero sums guarded: a row that sees no layer pixel, or a pixel no row sees, is
  // left alone rather than divided by zero.
  const Vec row_sum = P * Vec::Ones(P.cols());
  const Vec col_sum = P.transpose() * w;
  const Vec row_scale = (row_sum.array() > 0).select(w.array() / row_sum.array(), Scalar(0));
  const Vec col_scale = (col_sum.array() > 0).select(Scalar(options.relaxation) / col_sum.array(), Scalar(0));
  const double weight_total = static_cast<double>(w.sum());

  SartSummary<Scalar> summary;
  Vec residual(P.rows());
  auto rms = [&] { return weight_total > 0 ? std::sqrt(static_cast<double>((w.array() * residual.array().square()).sum()) / weight_total) : 0.0; };
  for (int it = 0; it < options.iterations; ++it) {
    residual.noalias() = b - P * (*l);
    if (options.record_residuals) summary.residual_rms.push_back(rms());
    const Vec scaled = residual.cwiseProduct(row_scale);
    const Vec step = P.transpose() * scaled;
    *l = (*l + step.cwiseProduct(col_scale)).cwiseMax(Scalar(options.lower)).cwiseMin(Scalar(options.upper));
  }
  if (options.record_residuals) {
    residual.noalias() = b - P * (*l);
    summary.residual_rms.push_back(rms());
  }
  summary.iterations = options.iterations;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary;
}

template Result<SartSummary<float>> sart_solve<float>(const AssembledProjection<float>&, const Eigen::VectorXf&,
                                                      const SartOptions&, Eigen::VectorXf*);
template Result<SartSummary<double>> sart_solve<double>(const AssembledProjection<double>&, const Eigen::VectorXd&,
                                                        const SartOptions&, Eigen::VectorXd*);

}  // namespace fro::solver::baseline
