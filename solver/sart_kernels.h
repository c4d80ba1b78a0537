// The two passes over the rows and columns that every SART iteration makes besides its products:
// the scaled residual with its weighted sum of squares, and the clamped step. Written out with
// AVX2 for one and three interleaved channels. Why: as plain loops over x[i * C + c] with a double
// accumulator per channel they ran at about 2 ns per value (a dependent add per value through
// memory the compiler could not keep in registers) and took 29 of the realtime frame's 76 ms of
// iterations, more than half of what the products take (docs/PERFORMANCE.md).
#pragma once

#include <cstdint>

namespace fro::solver::detail {

// Rows [r0, r1) of C interleaved channels, value e = r * C + c, with product = P z:
//   res[e] = (b[e] - product[e]) * row_scale[r]             (SART's scaled residual)
//   sq[c] += row_weight[r] * (b[e] - product[e])^2, in double (the weighted squared residual)
// res may be product (in place), or null: the sums alone (rows whose residual no adjoint reads),
// with the same bits. The order of the additions depends on (r0, r1) and C only, never on threads.
void scaled_residual(int C, std::int64_t r0, std::int64_t r1, const float* b, const float* row_weight, const float* row_scale,
                     const float* product, float* res, double* sq);

// Columns [i0, i1): x[e] = clamp(x[e] + lambda * d, 0, 1), e = i * C + c, with SART's correction
// d = grad[e] * col_step[i] (mu = 0), or d = (grad[e] + mu (x0[e] - x[e])) * col_step[i] (a pull of
// weight mu toward x0). Bit for bit the scalar formula, for any C.
void sart_step(int C, std::int64_t i0, std::int64_t i1, const float* grad, const float* col_step, float lambda, float mu,
               const float* x0, float* x);

}  // namespace fro::solver::detail
