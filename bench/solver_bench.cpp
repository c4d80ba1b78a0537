// Forward-model products and solver iterations (issue 3). Sizes: "offline" is the paper's case
// (2 layers 700x350, retina 1200x600, 7 gazes x 5 focal depths, step weights, 11x11 pupil
// samples); "half" halves every image side. The fast model's error against exact is reported as the
// counter rel_rms_vs_exact (RMS of P_fast x - P_exact x over RMS of P_exact x, x = linear blending of
// the Fig. 4 scene).
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>

#include <opencv2/imgproc.hpp>

#include "solver/adaptive.h"
#include "solver/baseline/bench_scenes.h"
#include "solver/forward_model.h"
#include "solver/problem.h"
#include "solver/scene.h"
#include "solver/solve.h"
#include "solver/targets.h"

namespace fro::solver {
namespace {

ProblemSpec spec_for(int scale_div) {
  ProblemSpec s;
  s.stack = optics::LayerStack::with_depths({1.6, 0.4}, {700 / scale_div, 350 / scale_div, 38, 19});
  s.retina = {1200 / scale_div, 600 / scale_div, 38, 19};
  s.focal_depths_d = {0.4, 0.7, 1.0, 1.3, 1.6};
  s.weights = WeightKind::kStep;
  return s;
}

ModelSetup setup_for(const ProblemSpec& s) {
  ModelSetup m;
  m.stack = s.stack;
  m.retina = s.retina;
  for (double f : s.focal_depths_d)
    for (const auto& g : s.gazes) m.views.push_back(eye_view(s.eye, g, f, s.pupil_samples));
  const auto w = retinal_weights(s.retina, s.weights, s.weight_params);
  for (size_t i = 0; i < w.size(); ++i)
    if (w[i] > 0) m.kept_rows.push_back(static_cast<std::int32_t>(i));
  m.precompute_budget_bytes = std::uint64_t{4} << 30;
  return m;
}

// A Fig. 4-like picture: stationary texture, full range.
Scene picture(int w, int h) {
  cv::Mat img(h, w, CV_32FC1);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(0, 1);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) img.at<float>(r, c) = u(rng);
  cv::Mat b;
  cv::GaussianBlur(img, b, cv::Size(0, 0), 1.2);
  cv::normalize(b, b, 0, 1, cv::NORM_MINMAX);
  b = cv::min(cv::max(b, 0.0), 1.0);  // normalize may leave -1e-8
  return Scene::single_plane(b, 1.0);
}

struct Case {
  std::unique_ptr<ForwardModel> exact, fast;
  std::vector<float> x, y_exact;
};

Case& get_case(int scale_div) {
  static std::map<int, Case> cases;
  auto it = cases.find(scale_div);
  if (it != cases.end()) return it->second;
  Case c;
  const ProblemSpec s = spec_for(scale_div);
  auto exact = make_forward_model(ModelKind::kExact, setup_for(s));
  auto fast = make_forward_model(ModelKind::kFast, setup_for(s));
  auto blended = linear_blend(picture(700, 350), s.stack);
  for (const Status& st : {exact.status(), fast.status(), blended.status()})
    if (!st.ok()) {
      std::fprintf(stderr, "bench_solver: %s\n", st.to_string().c_str());
      std::abort();
    }
  c.exact = std::move(*exact);
  c.fast = std::move(*fast);
  auto layers = std::move(*blended);
  c.x.resize(c.exact->cols());
  detail::pack_channel(layers, 0, s.stack, c.x.data());
  c.y_exact.resize(c.exact->rows());
  c.exact->apply(c.x.data(), c.y_exact.data());
  return cases.emplace(scale_div, std::move(c)).first->second;
}

void report(benchmark::State& state, const ForwardModel& m, const Case& c) {
  state.counters["rows"] = static_cast<double>(m.rows());
  state.counters["model_mb"] = static_cast<double>(m.memory_bytes()) / (1 << 20);
  state.counters["setup_s"] = m.setup_seconds();
  if (&m == c.fast.get()) {
    std::vector<float> y(m.rows());
    m.apply(c.x.data(), y.data());
    double se = 0, ss = 0;
    for (size_t i = 0; i < y.size(); ++i) se += (y[i] - c.y_exact[i]) * (y[i] - c.y_exact[i]), ss += c.y_exact[i] * c.y_exact[i];
    state.counters["rel_rms_vs_exact"] = std::sqrt(se / ss);
  }
}

void BM_Apply(benchmark::State& state) {
  Case& c = get_case(static_cast<int>(state.range(0)));
  const ForwardModel& m = state.range(1) ? *c.fast : *c.exact;
  std::vector<float> y(m.rows());
  for (auto _ : state) {
    m.apply(c.x.data(), y.data());
    benchmark::DoNotOptimize(y.data());
  }
  report(state, m, c);
}

void BM_Adjoint(benchmark::State& state) {
  Case& c = get_case(static_cast<int>(state.range(0)));
  const ForwardModel& m = state.range(1) ? *c.fast : *c.exact;
  std::vector<float> x(m.cols());
  for (auto _ : state) {
    m.adjoint(c.y_exact.data(), x.data());
    benchmark::DoNotOptimize(x.data());
  }
  report(state, m, c);
}

// The realtime case (issue 4's goal): retina 700x350, 35 views, step weights, 5 iterations, the
// model built once (Solver), each frame rendering its targets and warm-starting from the last.
void BM_RealtimeSolve(benchmark::State& state) {
  ProblemSpec s = spec_for(1);
  s.retina = {700, 350, 38, 19};
  SolveOptions o;
  o.iterations = 5;
  o.model = state.range(0) ? ModelKind::kFast : ModelKind::kExact;
  auto solver = Solver::create(s, o);
  if (!solver.ok()) {
    state.SkipWithError(solver.status().to_string().c_str());
    return;
  }
  const Scene scene = picture(700, 350);
  auto first = (*solver)->solve(scene);
  std::vector<cv::Mat> layers = first->layers;
  double iter_s = 0;
  for (auto _ : state) {
    auto r = (*solver)->solve(scene, &layers);
    layers = r->layers;
    iter_s += r->summary.solve_s;
  }
  state.counters["model_setup_s"] = (*solver)->model()->setup_seconds();
  state.counters["iterations_s"] = iter_s / state.iterations();
  state.counters["rows"] = static_cast<double>((*solver)->model()->rows());
}
BENCHMARK(BM_RealtimeSolve)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// args: {size divisor, 0 exact / 1 fast}
BENCHMARK(BM_Apply)->ArgsProduct({{2, 1}, {0, 1}})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_Adjoint)->ArgsProduct({{2, 1}, {0, 1}})->Unit(benchmark::kMillisecond)->UseRealTime();

// The fast model's products at the size of `fro bench --case realtime` (the paper's system 2,
// layers 700x350 at 1.0/0.4 D, retina 700x350, focal depths 0.4-1.0 D in 5 steps x 7 gazes, 11x11
// pupil samples, step weights): what SART calls 11 times per channel and frame.
struct RealtimeProducts {
  std::unique_ptr<ForwardModel> fast;
  std::vector<float> x, y;
};
RealtimeProducts& realtime_products() {
  static RealtimeProducts p = [] {
    ProblemSpec s;
    s.stack = optics::LayerStack::paper_system2();
    s.retina = {700, 350, 38, 19};
    s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
    s.weights = WeightKind::kStep;
    auto fast = make_forward_model(ModelKind::kFast, setup_for(s));
    if (!fast.ok()) {
      std::fprintf(stderr, "bench_solver: %s\n", fast.status().to_string().c_str());
      std::abort();
    }
    RealtimeProducts r;
    r.fast = std::move(*fast);
    std::mt19937 rng(9);
    std::uniform_real_distribution<float> u(0, 1);
    r.x.resize(r.fast->cols());
    r.y.resize(r.fast->rows());
    for (auto& v : r.x) v = u(rng);
    for (auto& v : r.y) v = u(rng);
    return r;
  }();
  return p;
}

// arg: 0 apply, 1 adjoint
void BM_RealtimeFastProduct(benchmark::State& state) {
  RealtimeProducts& p = realtime_products();
  std::vector<float> out(state.range(0) ? p.x.size() : p.y.size());
  for (auto _ : state) {
    if (state.range(0)) p.fast->adjoint(p.y.data(), out.data());
    else p.fast->apply(p.x.data(), out.data());
    benchmark::DoNotOptimize(out.data());
  }
  state.counters["rows"] = static_cast<double>(p.fast->rows());
  state.counters["model_mb"] = static_cast<double>(p.fast->memory_bytes()) / (1 << 20);
}
BENCHMARK(BM_RealtimeFastProduct)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// Colour in one pass: apply_channels / adjoint_channels over C interleaved channels (the solver's
// colour products). items_per_second counts channel-products, so C = 3 against C = 1 reads as the
// batching's gain per channel. args: {size: 0 realtime, 1 offline; model: 0 exact, 1 fast;
// channels C; 0 apply, 1 adjoint}. The exact model at the realtime size is not built here.
void BM_ChannelsProduct(benchmark::State& state) {
  const int C = static_cast<int>(state.range(2));
  const ForwardModel* m = nullptr;
  if (state.range(0) == 0) {
    m = realtime_products().fast.get();
  } else {
    Case& c = get_case(1);
    m = state.range(1) ? c.fast.get() : c.exact.get();
  }
  std::mt19937 rng(13);
  std::uniform_real_distribution<float> u(0, 1);
  std::vector<float> x(static_cast<size_t>(m->cols()) * C), y(static_cast<size_t>(m->rows()) * C);
  for (auto& v : x) v = u(rng);
  for (auto& v : y) v = u(rng);
  for (auto _ : state) {
    if (state.range(3)) m->adjoint_channels(y.data(), x.data(), C);
    else m->apply_channels(x.data(), y.data(), C);
    benchmark::DoNotOptimize(x.data());
    benchmark::DoNotOptimize(y.data());
  }
  state.SetItemsProcessed(state.iterations() * C);
  state.counters["rows"] = static_cast<double>(m->rows());
}
BENCHMARK(BM_ChannelsProduct)
    ->ArgsProduct({{0}, {1}, {1, 3}, {0, 1}})
    ->ArgsProduct({{1}, {0, 1}, {1, 3}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// AdaptiveStream at the realtime size (the paper's system 2, retina 700x350, 35 views, step
// weights, fast model and fast targets, 5 SART iterations): one streamed frame of the realtime
// case's moving object, 12 frames round and round, warm-started from the last. frame_targets_ms:
// the targets' time the frame's solve reports (the render the stream looked at included).
void BM_AdaptiveStreamFrame(benchmark::State& state) {
  ProblemSpec s;
  s.stack = optics::LayerStack::paper_system2();
  s.retina = {700, 350, 38, 19};
  s.focal_depths_d = {0.4, 0.55, 0.7, 0.85, 1.0};
  s.weights = WeightKind::kStep;
  SolveOptions o;
  o.model = ModelKind::kFast;
  o.targets = TargetKind::kFast;
  o.iterations = 5;
  auto stream = AdaptiveStream::create(s, o);
  auto frames = baseline::moving_object_sequence(baseline::SceneGeometry{}, 1.0, 0.4, 0.10, 0.5, 12);
  if (!stream.ok() || !frames.ok()) {
    state.SkipWithError((stream.ok() ? frames.status() : stream.status()).to_string().c_str());
    return;
  }
  for (int k = 0; k < 2; ++k) (void)(*stream)->next((*frames)[static_cast<size_t>(k)]);  // the first, full renders
  size_t i = 2;
  double targets_s = 0;
  int solved = 0;
  for (auto _ : state) {
    auto f = (*stream)->next((*frames)[i++ % frames->size()]);
    if (!f.ok()) {
      state.SkipWithError(f.status().to_string().c_str());
      return;
    }
    if (!f->reused) targets_s += f->summary.targets_s, ++solved;
  }
  state.counters["frame_targets_ms"] = solved ? 1e3 * targets_s / solved : 0.0;
}
BENCHMARK(BM_AdaptiveStreamFrame)->Unit(benchmark::kMillisecond)->UseRealTime();

// A stream's per-frame blend at the realtime size (paper system 2, the realtime case's moving
// object, 12 frames round and round): arg 0 linear_blend of each frame in full, 1 update_linear_blend
// from the previous frame's blend (what `--realtime-start patched` runs).
void BM_StreamBlend(benchmark::State& state) {
  const optics::LayerStack stack = optics::LayerStack::paper_system2();
  auto frames = baseline::moving_object_sequence(baseline::SceneGeometry{}, 1.0, 0.4, 0.10, 0.5, 12);
  if (!frames.ok()) {
    state.SkipWithError(frames.status().to_string().c_str());
    return;
  }
  auto blend = linear_blend(frames->front(), stack);
  size_t i = 1;
  for (auto _ : state) {
    const Scene& before = (*frames)[(i - 1) % frames->size()];
    const Scene& now = (*frames)[i % frames->size()];
    blend = state.range(0) ? update_linear_blend(before, *blend, now, stack) : linear_blend(now, stack);
    if (!blend.ok()) {
      state.SkipWithError(blend.status().to_string().c_str());
      return;
    }
    ++i;
  }
}
BENCHMARK(BM_StreamBlend)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace fro::solver
