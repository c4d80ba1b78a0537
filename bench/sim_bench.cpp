// The simulated camera's capture cost (issue 5: one 1280 x 720 capture with 11 x 11 pupil samples in
// under 100 ms on the 2-core machine) and the fast renderer's distance from the full ray trace.
//
//   build-sim/bin/bench_sim --benchmark_counters_tabular=true
//
// Each capture changes the stage angle, so no render is reused (a bench session moves the stage
// between captures); BM_CaptureSameView is frame averaging, where only the noise is new.
#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <ctime>

#include <opencv2/imgproc.hpp>

#include "sim/rig.h"

namespace {

using namespace fro;

// CPU time of the whole process (all threads), ms: on a shared machine whose load inflates wall time,
// this is what a capture costs.
double process_cpu_ms() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

cv::Mat texture(cv::Size size, uint64_t seed, double blur_px) {
  cv::Mat img(size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  if (blur_px > 0) cv::GaussianBlur(img, img, cv::Size(0, 0), blur_px);
  return img;
}

std::shared_ptr<sim::SimRig> make_rig(int oversampling, sim::SensorKind sensor = sim::SensorKind::kMono) {
  sim::SimOptions o;  // 1280 x 720, 11 x 11 pupil samples, imperfections and noise on
  o.blur_oversampling = oversampling;
  o.sensor = sensor;
  auto rig = sim::SimRig::create(o).value();
  for (int j = 0; j < 2; ++j) {
    auto panel = rig->panel(j).value();
    (void)panel->show(texture(panel->size(), 10 + j, 1.0));
    (void)panel->commit();
  }
  return rig;
}

void BM_Capture1280x720(benchmark::State& state) {
  const int oversampling = static_cast<int>(state.range(0));
  const auto sensor = state.range(1) ? sim::SensorKind::kBayerRggb : sim::SensorKind::kMono;
  auto rig = make_rig(oversampling, sensor);
  auto cam = rig->camera();
  capture::CameraSettings s;
  s.focus_d = 0.7;
  if (!cam->configure(s).ok() || !cam->start().ok()) state.SkipWithError("camera refused to start");
  double angle = -5.0;
  const double cpu0 = process_cpu_ms();
  for (auto _ : state) {
    rig->set_stage_angle_deg(angle);
    angle = angle >= 5.0 ? -5.0 : angle + 0.37;
    auto frame = cam->grab(std::chrono::milliseconds(5000));
    if (!frame.ok()) state.SkipWithError(frame.status().to_string().c_str());
    benchmark::DoNotOptimize(frame->image.data);
  }
  state.counters["process_cpu_ms"] = (process_cpu_ms() - cpu0) / static_cast<double>(state.iterations());
  state.counters["oversampling"] = oversampling;
  state.counters["bayer"] = static_cast<double>(state.range(1));
}
BENCHMARK(BM_Capture1280x720)->Args({2, 0})->Args({1, 0})->Args({2, 1})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_CaptureSameView(benchmark::State& state) {
  auto rig = make_rig(2);
  auto cam = rig->camera();
  if (!cam->start().ok()) state.SkipWithError("camera refused to start");
  for (auto _ : state) {
    auto frame = cam->grab(std::chrono::milliseconds(5000));
    benchmark::DoNotOptimize(frame->image.data);
  }
}
BENCHMARK(BM_CaptureSameView)->Unit(benchmark::kMillisecond)->UseRealTime();

double psnr(const cv::Mat& reference, const cv::Mat& test) {
  double peak;
  cv::minMaxLoc(reference.reshape(1), nullptr, &peak);
  const double mse = cv::norm(reference, test, cv::NORM_L2SQR) / static_cast<double>(reference.total() * reference.channels());
  return 10.0 * std::log10(peak * peak / std::max(mse, 1e-30));
}

// The ray trace of a 160 x 90 corner and centre of the full sensor (where the fast renderer's
// footprint is furthest from and at the centre pixel's), against the fast renderer: counters give the
// PSNR (peak = the trace's maximum) for a fine texture (blur 1 panel pixel, the worst case) at
// turn 5 deg, focus 0.7 D (both layers 0.3 D out of focus).
void BM_RayTraceRegion(benchmark::State& state) {
  const int oversampling = static_cast<int>(state.range(0));
  auto rig = make_rig(oversampling);
  const sim::ViewState view{5.0, 0.7};
  const cv::Rect centre(560, 315, 160, 90), corner(0, 0, 160, 90);
  cv::Mat trace;
  for (auto _ : state) {
    trace = rig->render_luminance(view, corner, sim::RenderMode::kRayTrace).value();
    benchmark::DoNotOptimize(trace.data);
  }
  const cv::Mat fast_corner = rig->render_luminance(view, corner, sim::RenderMode::kFast).value();
  const cv::Mat trace_centre = rig->render_luminance(view, centre, sim::RenderMode::kRayTrace).value();
  const cv::Mat fast_centre = rig->render_luminance(view, centre, sim::RenderMode::kFast).value();
  state.counters["oversampling"] = oversampling;
  state.counters["psnr_corner_db"] = psnr(trace, fast_corner);
  state.counters["psnr_centre_db"] = psnr(trace_centre, fast_centre);
}
BENCHMARK(BM_RayTraceRegion)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime()->Iterations(1);

}  // namespace
