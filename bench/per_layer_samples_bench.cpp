// The exact model with pupil samples per layer and focus (ProblemSpec::pupil_samples_by_focus_layer,
// as the adaptive plan sets them) against the same problem with the largest count on every layer
// (what the plan used before the models took per-layer samples). The problem: the offline case of
// issue 4 (layers 700x350 at 1.0/0.4 D, retina 1200x600, 5 focal depths 0.4..1.0 D x 7 gazes, step
// weights) divided by `div` per image side, planned for the full-field RGB-D scene with fro solve's
// auto options (at least 4 samples per side) or the blur rule alone (at least 1).
//
// BM_ExactSetup: Solver::create (views, rows, the exact model's plane maps and precomputed rows).
// Counters: model_mb (ForwardModel::memory_bytes), model_setup_s (its own setup time), samples
// (pupil samples per view, summed over the layers, mean over views). BM_ExactApply: one product P x.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <tuple>

#include "solver/adaptive.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/solve.h"

namespace fro::solver {
namespace {

enum class Variant { kPerLayer, kLargest };

ProblemSpec offline_spec(int div) {
  ProblemSpec s;
  s.stack = optics::LayerStack::with_depths({1.0, 0.4}, {700 / div, (350 + div - 1) / div, 38.0, 19.0});
  s.retina = {1200 / div, 600 / div, 38.0, 19.0};
  s.gazes = ProblemSpec::horizontal_gazes(-15, 15, 5);
  s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
  s.pupil_samples = 11;
  s.weights = WeightKind::kStep;
  return s;
}

SolveOptions exact_options() {
  SolveOptions o;
  o.method = Method::kFro;
  o.model = ModelKind::kExact;
  return o;
}

[[noreturn]] void die(const Status& st) {
  std::fprintf(stderr, "bench_per_layer_samples: %s\n", st.to_string().c_str());
  std::abort();
}

// The planned problem (per-layer counts), or the same with the largest count everywhere.
const ProblemSpec& planned_spec(int div, int min_samples, Variant variant) {
  static std::map<std::tuple<int, int, Variant>, ProblemSpec> cache;
  const auto key = std::make_tuple(div, min_samples, variant);
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  const ProblemSpec full = offline_spec(div);
  baseline::SceneGeometry g;
  g.width = full.stack.layers[0].sampling.width;
  g.height = full.stack.layers[0].sampling.height;
  auto scene = baseline::full_field_rgbd(g, 0.4, 1.0);
  if (!scene.ok()) die(scene.status());
  AdaptiveOptions ao = auto_adaptive_options();
  ao.min_pupil_samples = min_samples;
  auto plan = plan_adaptive(*scene, full, exact_options(), ao);
  if (!plan.ok()) die(plan.status());
  ProblemSpec s = plan->spec;
  if (variant == Variant::kLargest) s.pupil_samples_by_focus_layer.clear();
  return cache.emplace(key, s).first->second;
}

double mean_samples_per_view(const ForwardModel& P) {
  double total = 0;
  for (const View& v : P.setup().views)
    for (int j = 0; j < P.num_layers(); ++j) total += static_cast<double>(v.samples_of_layer(static_cast<size_t>(j)).size());
  return total / P.num_views();
}

void BM_ExactSetup(benchmark::State& state, int div, int min_samples, Variant variant) {
  const ProblemSpec& spec = planned_spec(div, min_samples, variant);
  double model_mb = 0, model_s = 0, samples = 0;
  for (auto _ : state) {
    auto solver = Solver::create(spec, exact_options());
    if (!solver.ok()) die(solver.status());
    const ForwardModel& P = *(*solver)->model();
    model_mb = static_cast<double>(P.memory_bytes()) / (1 << 20);
    model_s = P.setup_seconds();
    samples = mean_samples_per_view(P);
    benchmark::DoNotOptimize(solver);
  }
  state.counters["model_mb"] = model_mb;
  state.counters["model_setup_s"] = model_s;
  state.counters["samples"] = samples;
}

void BM_ExactApply(benchmark::State& state, int div, int min_samples, Variant variant) {
  auto solver = Solver::create(planned_spec(div, min_samples, variant), exact_options());
  if (!solver.ok()) die(solver.status());
  const ForwardModel& P = *(*solver)->model();
  std::vector<float> x(static_cast<size_t>(P.cols()), 0.5f), y(static_cast<size_t>(P.rows()));
  for (auto _ : state) {
    P.apply(x.data(), y.data());
    benchmark::DoNotOptimize(y.data());
  }
  state.counters["rows"] = static_cast<double>(P.rows());
}

void register_all() {
  for (int div : {4, 2, 1})
    for (int min_samples : {4, 1})
      for (Variant v : {Variant::kPerLayer, Variant::kLargest}) {
        const std::string name = "/div" + std::to_string(div) + "/min" + std::to_string(min_samples) +
                                 (v == Variant::kPerLayer ? "/per_layer" : "/largest");
        benchmark::RegisterBenchmark(("BM_ExactSetup" + name).c_str(), BM_ExactSetup, div, min_samples, v)
            ->Unit(benchmark::kMillisecond)
            ->Iterations(div == 1 ? 1 : 3);
        benchmark::RegisterBenchmark(("BM_ExactApply" + name).c_str(), BM_ExactApply, div, min_samples, v)->Unit(benchmark::kMillisecond);
      }
}
[[maybe_unused]] const int registered = (register_all(), 0);

}  // namespace
}  // namespace fro::solver
