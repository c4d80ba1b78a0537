// Plain SART on the assembled matrix, as the paper used it (optics.md, "Solving"):
//   l <- clamp(l + lambda D P'^T M (b' - P' l), 0, 1),  P' = W P, b' = W b,
//   M = diag(1 / row sums of P'), D = diag(1 / column sums of P'), zero sums guarded.
// With P stored unweighted and W diagonal, M (b' - P' l) = (b - P l) / rowsum(P) row by row, so the
// weights only enter through P'^T and the column sums. Single-threaded on purpose: it is the
// paper's "without parallelization" baseline. Templated on the scalar so that a double run can be
// compared with the float one (docs/PERFORMANCE.md, "float against double").
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/status.h"
#include "solver/baseline/assembled_projection.h"

namespace fro::solver::baseline {

struct SartOptions {
  int iterations = 100;
  double relaxation = 1.0;  // lambda, in (0, 2)
  double lower = 0.0, upper = 1.0;
  // Also record the weighted RMS residual before each iteration (costs nothing extra: SART forms
  // the residual anyway).
  bool record_residuals = true;
};

Status validate(const SartOptions& options);

template <typename Scalar>
struct SartSummary {
  int iterations = 0;
  double seconds = 0;
  std::vector<double> residual_rms;  // sqrt(sum w r^2 / sum w), before each iteration and after the last
};

// Runs SART from `l` (in place). `b` is gather_targets()'s right-hand side for the same projection.
template <typename Scalar>
Result<SartSummary<Scalar>> sart_solve(const AssembledProjection<Scalar>& projection,
                                       const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& b, const SartOptions& options,
                                       Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* l);

}  // namespace fro::solver::baseline
