// The baseline users have today (solver/baseline/: the assembled Eigen sparse projection and plain
// single-threaded SART), as Google Benchmark targets beside `fro bench`, which runs it side by side
// with our solver in one process. Sizes: the offline case of issue 4 divided by `scale` per image side
// (layers 700x350 at 1.0/0.4 D, retina 1200x600 over 38x19 deg, 5 focal depths x 7 gazes, 11x11
// pupil samples, step weights). Counters: rows and entries of the matrix, its bytes.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>

#include "solver/baseline/assembled_projection.h"
#include "solver/baseline/sart.h"

namespace fro::solver::baseline {
namespace {

BaselineSpec spec_for(int scale) {
  BaselineSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {700 / scale, 350 / scale, 38.0, 19.0});
  s.retina = {1200 / scale, 600 / scale, 38.0, 19.0};
  return s;
}

template <typename Scalar>
const AssembledProjection<Scalar>& cached_projection(int scale) {
  static std::map<int, std::unique_ptr<AssembledProjection<Scalar>>> cache;
  auto& slot = cache[scale];
  if (!slot) {
    auto p = assemble_projection<Scalar>(spec_for(scale));
    if (!p.ok()) {
      std::fprintf(stderr, "baseline assembly failed: %s\n", p.status().to_string().c_str());
      std::abort();
    }
    slot = std::make_unique<AssembledProjection<Scalar>>(std::move(*p));
  }
  return *slot;
}

void set_matrix_counters(benchmark::State& state, std::int64_t rows, std::int64_t entries, std::int64_t bytes) {
  state.counters["rows"] = static_cast<double>(rows);
  state.counters["entries"] = static_cast<double>(entries);
  state.counters["matrix_mib"] = static_cast<double>(bytes) / (1 << 20);
}

// Assembly of the float matrix (the paper's precomputation), single-threaded.
void BM_BaselineAssembly(benchmark::State& state) {
  const BaselineSpec spec = spec_for(static_cast<int>(state.range(0)));
  std::int64_t rows = 0, entries = 0, bytes = 0;
  for (auto _ : state) {
    auto p = assemble_projection<float>(spec);
    if (!p.ok()) {
      state.SkipWithError(p.status().to_string().c_str());
      return;
    }
    rows = p->summary.rows, entries = p->summary.entries, bytes = p->summary.matrix_bytes;
    benchmark::DoNotOptimize(p->matrix.valuePtr());
  }
  set_matrix_counters(state, rows, entries, bytes);
}
BENCHMARK(BM_BaselineAssembly)->Arg(4)->Arg(2)->Unit(benchmark::kMillisecond)->Iterations(1);

// Ten plain SART iterations on the prebuilt matrix (each: one product with P, one with P^T, the
// scalings), after the row and column sums SART computes first (two more products): 22 products per
// benchmark iteration. Range 1: 0 float, 1 double. Targets and start: uniform random in [0, 1].
template <typename Scalar>
void sart_iteration(benchmark::State& state) {
  const int scale = static_cast<int>(state.range(0));
  const AssembledProjection<Scalar>& p = cached_projection<Scalar>(scale);
  using Vec = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0, 1);
  Vec b(p.matrix.rows()), l(p.matrix.cols());
  for (Eigen::Index i = 0; i < b.size(); ++i) b[i] = u(rng);
  for (Eigen::Index i = 0; i < l.size(); ++i) l[i] = u(rng);
  SartOptions o;
  o.iterations = 10;
  o.record_residuals = false;
  for (auto _ : state) {
    auto s = sart_solve<Scalar>(p, b, o, &l);
    if (!s.ok()) {
      state.SkipWithError(s.status().to_string().c_str());
      return;
    }
    benchmark::DoNotOptimize(l.data());
  }
  set_matrix_counters(state, p.summary.rows, p.summary.entries, p.summary.matrix_bytes);
}
void BM_BaselineSart10(benchmark::State& state) {
  if (state.range(1) == 0) sart_iteration<float>(state);
  else sart_iteration<double>(state);
}
BENCHMARK(BM_BaselineSart10)->Args({4, 0})->Args({4, 1})->Args({2, 0})->Args({1, 0})->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace fro::solver::baseline
