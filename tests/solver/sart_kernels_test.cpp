// The vectorised SART passes against the formulas written out value by value, over channel counts
// with and without a vector path and ranges that start and end off the vector width.
#include "solver/sart_kernels.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "tests/solver/test_util.h"

namespace fro::solver::detail {
namespace {

using testing::random_vector;

struct Range {
  std::int64_t from, to;
};
const Range kRanges[] = {{0, 0}, {0, 1}, {0, 7}, {0, 8}, {3, 29}, {5, 261}, {0, 1000}};

TEST(SartKernelsTest, ScaledResidualMatchesTheFormula) {
  for (int C : {1, 2, 3, 4}) {
    for (const Range& rg : kRanges) {
      const std::int64_t n = 1000;
      const std::vector<float> b = random_vector(n * C, 1), w = random_vector(n, 2), s = random_vector(n, 3);
      const std::vector<float> product = random_vector(n * C, 4);
      // In place (res is the product) and out of place (res starts as something else).
      for (bool in_place : {true, false}) {
      std::vector<float> res = in_place ? product : random_vector(n * C, 9), want = res;
      std::vector<double> sq(C, 0.5), want_sq(C, 0.5);
      for (std::int64_t r = rg.from; r < rg.to; ++r)
        for (int c = 0; c < C; ++c) {
          const std::int64_t e = r * C + c;
          const float d = b[e] - product[e];
          want[e] = d * s[r];
          want_sq[c] += static_cast<double>(w[r]) * d * d;
        }
      scaled_residual(C, rg.from, rg.to, b.data(), w.data(), s.data(), in_place ? res.data() : product.data(), res.data(), sq.data());
      for (std::int64_t e = 0; e < n * C; ++e) ASSERT_EQ(res[e], want[e]) << "C " << C << " value " << e;
      for (int c = 0; c < C; ++c) EXPECT_NEAR(sq[c], want_sq[c], 1e-12 * std::max(1.0, want_sq[c])) << "C " << C << " channel " << c;
      // The sums alone (no residual written): the same bits.
      std::vector<double> sums_only(C, 0.5);
      scaled_residual(C, rg.from, rg.to, b.data(), w.data(), s.data(), product.data(), nullptr, sums_only.data());
      EXPECT_EQ(sums_only, sq) << "C " << C;
      }
    }
  }
}

TEST(SartKernelsTest, ScaledResidualSumIsTheSameBitsEveryCall) {
  const std::int64_t n = 777;
  const std::vector<float> b = random_vector(n * 3, 5), w = random_vector(n, 6), s = random_vector(n, 7), p = random_vector(n * 3, 8);
  std::vector<double> first;
  for (int k = 0; k < 3; ++k) {
    std::vector<float> res(p.size());
    std::vector<double> sq(3, 0.0);
    scaled_residual(3, 0, n, b.data(), w.data(), s.data(), p.data(), res.data(), sq.data());
    if (k == 0) first = sq;
    else EXPECT_EQ(sq, first);
  }
}

TEST(SartKernelsTest, StepMatchesTheFormulaWithAndWithoutAPrior) {
  for (int C : {1, 2, 3, 4}) {
    for (float mu : {0.f, 0.7f}) {
      for (const Range& rg : kRanges) {
        const std::int64_t n = 1000;
        // Gradients of both signs and steps large enough that the clamp acts on some values.
        std::vector<float> g = random_vector(n * C, 11);
        for (float& v : g) v = 4 * v - 2;
        const std::vector<float> step = random_vector(n, 12), x0 = random_vector(n * C, 13);
        std::vector<float> x = random_vector(n * C, 14), want = x;
        for (std::int64_t i = rg.from; i < rg.to; ++i)
          for (int c = 0; c < C; ++c) {
            const std::int64_t e = i * C + c;
            const float d = mu > 0 ? (g[e] + mu * (x0[e] - want[e])) * step[i] : g[e] * step[i];
            want[e] = std::clamp(want[e] + 0.9f * d, 0.f, 1.f);
          }
        sart_step(C, rg.from, rg.to, g.data(), step.data(), 0.9f, mu, mu > 0 ? x0.data() : nullptr, x.data());
        int clamped = 0;
        for (std::int64_t e = 0; e < n * C; ++e) {
          // The vector path may fuse the multiply-add the scalar formula rounds twice: a few ulp.
          ASSERT_NEAR(x[e], want[e], 4e-7f) << "C " << C << " mu " << mu << " value " << e;
          clamped += (want[e] == 0.f || want[e] == 1.f) ? 1 : 0;
        }
        if (rg.to - rg.from == 1000) {
          EXPECT_GT(clamped, 0) << "the clamp was not exercised";
        }
      }
    }
  }
}

}  // namespace
}  // namespace fro::solver::detail
