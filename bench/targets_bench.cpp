// Fast targets for a stream of frames (issue 4, realtime case): a full render of every frame
// (detail::render_scene_targets_fast, what Solver::solve runs today) against the streaming renderer
// that re-renders only the tiles a change reaches (detail::FastTargetRenderer). Geometry of `fro
// bench --case realtime`: retina 700x350 over 38 x 19 deg, 7 gazes (-15..15 deg) x 5 focal depths
// (0.4..1.0 D), 11x11 pupil samples, step weights (the foveas' rows only); frames of
// moving_object_sequence (an object at 1.0 D covering 10 % of the field, moving 0.5 deg per frame
// over a textured background at 0.4 D). Counter tile_fraction: the share of tiles re-rendered.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <memory>

#include "solver/baseline/bench_scenes.h"
#include "solver/fast_target_renderer.h"
#include "solver/problem.h"
#include "solver/targets.h"

namespace fro::solver {
namespace {

constexpr int kFrames = 48;

detail::FastTargetGeometry realtime_geometry() {
  ProblemSpec s;
  s.retina = {700, 350, 38.0, 19.0};
  s.gazes = ProblemSpec::horizontal_gazes(-15, 15, 5);
  s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
  s.pupil_samples = 11;
  s.weights = WeightKind::kStep;
  detail::FastTargetGeometry g;
  g.retina = s.retina;
  g.default_fov_deg = {38.0, 19.0};
  for (double f : s.focal_depths_d)
    for (const auto& gaze : s.gazes) g.views.push_back(eye_view(s.eye, gaze, f, s.pupil_samples));
  const auto w = retinal_weights(s.retina, s.weights, s.weight_params);
  for (size_t i = 0; i < w.size(); ++i)
    if (w[i] > 0) g.pixels.push_back(static_cast<std::int32_t>(i));
  return g;
}

const std::vector<Scene>& frames() {
  static const std::vector<Scene> f = [] {
    auto r = baseline::moving_object_sequence(baseline::SceneGeometry{}, 1.0, 0.4, 0.10, 0.5, kFrames);
    if (!r.ok()) std::abort();
    return std::move(*r);
  }();
  return f;
}

void BM_RealtimeTargetsFull(benchmark::State& state) {
  const auto g = realtime_geometry();
  std::vector<float> targets;
  size_t f = 1;
  for (auto _ : state) {
    if (!detail::render_scene_targets_fast(frames()[f], g.default_fov_deg, g.views, g.retina, g.pixels, 3, targets).ok()) {
      state.SkipWithError("render failed");
      break;
    }
    benchmark::DoNotOptimize(targets.data());
    f = f + 1 < frames().size() ? f + 1 : 1;
  }
  state.counters["tile_fraction"] = 1.0;
}
BENCHMARK(BM_RealtimeTargetsFull)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_RealtimeTargetsIncremental(benchmark::State& state) {
  auto created = detail::FastTargetRenderer::create(realtime_geometry());
  if (!created.ok() || !(*created)->render(frames()[0], 3).ok()) {
    state.SkipWithError("setup failed");
    return;
  }
  auto& r = *created;
  size_t f = 1;
  double tiles = 0;
  std::int64_t n = 0;
  for (auto _ : state) {
    if (f == 0) {  // wrapping round jumps back across the field: render it outside the timing
      state.PauseTiming();
      (void)r->render(frames()[0], 3);
      f = 1;
      state.ResumeTiming();
    }
    auto rep = r->render(frames()[f], 3);
    if (!rep.ok()) {
      state.SkipWithError("render failed");
      break;
    }
    tiles += rep->tile_fraction();
    ++n;
    f = f + 1 < frames().size() ? f + 1 : 0;
  }
  state.counters["tile_fraction"] = n > 0 ? tiles / static_cast<double>(n) : 0.0;
}
BENCHMARK(BM_RealtimeTargetsIncremental)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace fro::solver
