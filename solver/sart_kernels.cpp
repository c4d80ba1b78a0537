#include "solver/sart_kernels.h"

#include <algorithm>

#ifdef __AVX2__
#include <immintrin.h>
#endif

namespace fro::solver::detail {

namespace {

void scaled_residual_scalar(int C, std::int64_t r0, std::int64_t r1, const float* b, const float* row_weight,
                            const float* row_scale, const float* product, float* res, double* sq) {
  for (std::int64_t r = r0; r < r1; ++r) {
    const float s = row_scale[r];
    const double w = row_weight[r];
    for (int c = 0; c < C; ++c) {
      const std::int64_t e = r * C + c;
      const float d = b[e] - product[e];
      if (res) res[e] = d * s;
      sq[c] += w * d * d;
    }
  }
}

void sart_step_scalar(int C, std::int64_t i0, std::int64_t i1, const float* grad, const float* col_step, float lambda,
                      float mu, const float* x0, float* x) {
  for (std::int64_t i = i0; i < i1; ++i)
    for (int c = 0; c < C; ++c) {
      const std::int64_t e = i * C + c;
      const float d = mu > 0 ? (grad[e] + mu * (x0[e] - x[e])) * col_step[i] : grad[e] * col_step[i];
      x[e] = std::clamp(x[e] + lambda * d, 0.f, 1.f);
    }
}

#ifdef __AVX2__
// Eight rows of three channels are 24 values in three vectors; a per-row value reaches its three
// lanes through these permutations (value l of the 24 belongs to row l / 3).
inline __m256i row_lanes3(int k) {
  return k == 0 ? _mm256_setr_epi32(0, 0, 0, 1, 1, 1, 2, 2)
                : (k == 1 ? _mm256_setr_epi32(2, 3, 3, 3, 4, 4, 4, 5) : _mm256_setr_epi32(5, 5, 6, 6, 6, 7, 7, 7));
}

// acc += w * d * d in double, over the 8 float lanes of w and d (two accumulators of 4).
inline void add_weighted_squares(__m256 w, __m256 d, __m256d& lo, __m256d& hi) {
  const __m256d dl = _mm256_cvtps_pd(_mm256_castps256_ps128(d)), dh = _mm256_cvtps_pd(_mm256_extractf128_ps(d, 1));
  const __m256d wl = _mm256_cvtps_pd(_mm256_castps256_ps128(w)), wh = _mm256_cvtps_pd(_mm256_extractf128_ps(w, 1));
  lo = _mm256_fmadd_pd(_mm256_mul_pd(wl, dl), dl, lo);
  hi = _mm256_fmadd_pd(_mm256_mul_pd(wh, dh), dh, hi);
}

// The 8 values' SART step: clamp(x + lambda * d, 0, 1), d = (g + mu (x0 - x)) * s or g * s.
template <bool kPrior>
inline __m256 step8(__m256 x, __m256 g, __m256 s, __m256 lambda, __m256 mu, const float* x0) {
  __m256 d;
  if constexpr (kPrior) d = _mm256_mul_ps(_mm256_add_ps(g, _mm256_mul_ps(mu, _mm256_sub_ps(_mm256_loadu_ps(x0), x))), s);
  else d = _mm256_mul_ps(g, s);
  const __m256 v = _mm256_add_ps(x, _mm256_mul_ps(lambda, d));
  return _mm256_min_ps(_mm256_max_ps(v, _mm256_setzero_ps()), _mm256_set1_ps(1.f));
}

template <bool kPrior>
std::int64_t sart_step_avx2(int C, std::int64_t i0, std::int64_t i1, const float* grad, const float* col_step, float lambda,
                            float mu, const float* x0, float* x) {
  const __m256 lam = _mm256_set1_ps(lambda), m = _mm256_set1_ps(mu);
  std::int64_t i = i0;
  if (C == 1) {
    for (; i + 8 <= i1; i += 8)
      _mm256_storeu_ps(x + i, step8<kPrior>(_mm256_loadu_ps(x + i), _mm256_loadu_ps(grad + i), _mm256_loadu_ps(col_step + i),
                                            lam, m, kPrior ? x0 + i : nullptr));
  } else {
    for (; i + 8 <= i1; i += 8) {
      const __m256 s8 = _mm256_loadu_ps(col_step + i);
      for (int k = 0; k < 3; ++k) {
        const std::int64_t e = i * 3 + 8 * k;
        const __m256 s = _mm256_permutevar8x32_ps(s8, row_lanes3(k));
        _mm256_storeu_ps(x + e, step8<kPrior>(_mm256_loadu_ps(x + e), _mm256_loadu_ps(grad + e), s, lam, m, kPrior ? x0 + e : nullptr));
      }
    }
  }
  return i;
}
#endif

}  // namespace

void scaled_residual(int C, std::int64_t r0, std::int64_t r1, const float* b, const float* row_weight, const float* row_scale,
                     const float* product, float* res, double* sq) {
#ifdef __AVX2__
  if (C == 1 || C == 3) {
    // Lane accumulators, folded into sq in a fixed order at the end: value l of a block of 8 * C
    // lies in lane l % 4 of accumulator l / 4, and belongs to channel l % C.
    __m256d acc[6] = {_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd(),
                      _mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd()};
    std::int64_t r = r0;
    for (; r + 8 <= r1; r += 8) {
      const __m256 w8 = _mm256_loadu_ps(row_weight + r), s8 = _mm256_loadu_ps(row_scale + r);
      for (int k = 0; k < C; ++k) {
        const std::int64_t e = r * C + 8 * k;
        const __m256 w = C == 1 ? w8 : _mm256_permutevar8x32_ps(w8, row_lanes3(k));
        const __m256 s = C == 1 ? s8 : _mm256_permutevar8x32_ps(s8, row_lanes3(k));
        const __m256 d = _mm256_sub_ps(_mm256_loadu_ps(b + e), _mm256_loadu_ps(product + e));
        if (res) _mm256_storeu_ps(res + e, _mm256_mul_ps(d, s));
        add_weighted_squares(w, d, acc[2 * k], acc[2 * k + 1]);
      }
    }
    alignas(32) double lanes[24];
    for (int k = 0; k < 2 * C; ++k) _mm256_store_pd(lanes + 4 * k, acc[k]);
    for (int l = 0; l < 8 * C; ++l) sq[l % C] += lanes[l];
    scaled_residual_scalar(C, r, r1, b, row_weight, row_scale, product, res, sq);
    return;
  }
#endif
  scaled_residual_scalar(C, r0, r1, b, row_weight, row_scale, product, res, sq);
}

void sart_step(int C, std::int64_t i0, std::int64_t i1, const float* grad, const float* col_step, float lambda, float mu,
               const float* x0, float* x) {
  std::int64_t i = i0;
#ifdef __AVX2__
  if (C == 1 || C == 3)
    i = mu > 0 ? sart_step_avx2<true>(C, i0, i1, grad, col_step, lambda, mu, x0, x)
               : sart_step_avx2<false>(C, i0, i1, grad, col_step, lambda, mu, x0, x);
#endif
  sart_step_scalar(C, i, i1, grad, col_step, lambda, mu, x0, x);
}

}  // namespace fro::solver::detail
