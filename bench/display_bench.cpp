// The display path per frame for two 700x350 panels: the per-colour alignment warp, gamma and
// 8-bit encoding, and the present on x11 panels. Goal: align + encode + present under 4 ms.
//
//   xvfb-run -a -s "-screen 0 1400x350x24" build/bin/bench_display
//
// Without an X server the x11 benchmarks report an error and the others still run.
#include <cstdlib>

#include <benchmark/benchmark.h>
#include <opencv2/highgui.hpp>

#include "display/output_pipeline.h"
#include "display/panel_group.h"
#include "display/x11/x11_panel.h"

namespace fro::display {
namespace {

const cv::Size kPanel(700, 350);

// A realistic correction: every channel scaled and shifted by a fraction of a pixel.
OutputPipelineOptions two_panels(int threads, DitherMode dither) {
  OutputPipelineOptions o;
  for (int layer = 0; layer < 2; ++layer) {
    PanelOutputConfig p{kPanel, layer == 1, false, {}};
    p.alignment[Channel::kR] = {{1.0012, 1.0009}, {0.31, -0.27}};
    p.alignment[Channel::kG] = {{1.0, 1.0}, {0.0, 0.0}};
    p.alignment[Channel::kB] = {{0.9988, 0.9991}, {-0.42, 0.18}};
    o.panels.push_back(p);
  }
  o.threads = threads;
  o.dither = dither;
  return o;
}

std::vector<cv::Mat> layer_images() {
  std::vector<cv::Mat> layers(2);
  for (auto& l : layers) {
    l.create(kPanel, CV_32FC3);
    cv::randu(l, 0.0f, 1.0f);
  }
  return layers;
}

void BM_AlignEncode(benchmark::State& state) {
  const int threads = static_cast<int>(state.range(0));
  const auto dither = static_cast<DitherMode>(state.range(1));
  Result<OutputPipeline> p = OutputPipeline::create(two_panels(threads, dither));
  if (!p.ok()) return state.SkipWithError(p.status().to_string().c_str());
  const std::vector<cv::Mat> layers = layer_images();
  std::vector<cv::Mat> encoded;
  uint64_t frame = 0;
  for (auto _ : state) {
    Status s = p->process_frame(layers, frame++, encoded);
    benchmark::DoNotOptimize(encoded[1].data);
    if (!s.ok()) return state.SkipWithError(s.to_string().c_str());
  }
  state.SetLabel(std::string("two 700x350 panels, threads=") + std::to_string(threads) + ", dither=" + dither_mode_name(dither));
}
BENCHMARK(BM_AlignEncode)
    ->ArgsProduct({{1, 2}, {static_cast<int>(DitherMode::kNone), static_cast<int>(DitherMode::kOrdered)}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_AlignOnly(benchmark::State& state) {
  Result<OutputPipeline> p = OutputPipeline::create(two_panels(1, DitherMode::kNone));
  const std::vector<cv::Mat> layers = layer_images();
  for (auto _ : state) {
    for (size_t i = 0; i < 2; ++i) {
      Result<cv::Mat> a = p->align(i, layers[i]);
      benchmark::DoNotOptimize(a->data);
    }
  }
  state.SetLabel("warp to float, two panels, one thread");
}
BENCHMARK(BM_AlignOnly)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_EncodeOnly(benchmark::State& state) {
  const Encoder enc(TransferFunction::kSrgb, static_cast<DitherMode>(state.range(0)));
  const std::vector<cv::Mat> layers = layer_images();
  for (auto _ : state) {
    for (const auto& l : layers) {
      Result<cv::Mat> e = enc.encode_image(l);
      benchmark::DoNotOptimize(e->data);
    }
  }
  state.SetLabel(std::string("encode two panels, dither=") + dither_mode_name(static_cast<DitherMode>(state.range(0))));
}
BENCHMARK(BM_EncodeOnly)->Arg(static_cast<int>(DitherMode::kNone))->Arg(static_cast<int>(DitherMode::kOrdered))->Unit(benchmark::kMillisecond)->UseRealTime();

// The x11 panels are opened once for the whole run (highgui keeps its windows per process).
PanelGroup* x11_group(std::string* why) {
  static std::unique_ptr<PanelGroup> group;
  static std::string error;
  if (!group && error.empty()) {
    const char* d = std::getenv("DISPLAY");
    if (d == nullptr || *d == '\0') {
      error = "DISPLAY unset: run under xvfb-run -a -s \"-screen 0 1400x350x24\"";
    } else {
      PanelRegistry r;
      add_hardware_backends(r);
      Result<PanelGroup> g = PanelGroup::open(r, {"x11:@0,0,700x350", "x11:@700,0,700x350"}, {.frame_rate_hz = 60});
      if (g.ok()) group = std::make_unique<PanelGroup>(std::move(g).value());
      else error = g.status().to_string();
    }
  }
  *why = error;
  return group.get();
}

void BM_PresentX11(benchmark::State& state) {
  std::string why;
  PanelGroup* g = x11_group(&why);
  if (g == nullptr) return state.SkipWithError(why.c_str());
  std::vector<cv::Mat> frames(2, cv::Mat(kPanel, CV_8UC3, cv::Scalar(40, 90, 160)));
  for (auto _ : state) {
    Result<PresentInfo> info = g->present(frames);
    if (!info.ok()) return state.SkipWithError(info.status().to_string().c_str());
  }
  state.SetLabel("present only, two x11 panels (imshow x2 + one event-loop turn)");
}
BENCHMARK(BM_PresentX11)->Unit(benchmark::kMillisecond)->UseRealTime();

// What the x11 backend's commit replaced: highgui's own waitKey(1) as the event-loop turn, on two
// plain highgui windows over the panels (the same imshow, a 1 ms spin of the loop after it).
void BM_PresentHighguiWaitKey(benchmark::State& state) {
  std::string why;
  if (x11_group(&why) == nullptr) return state.SkipWithError(why.c_str());
  const char* names[2] = {"bench waitKey 0", "bench waitKey 1"};
  const cv::Mat frame(kPanel, CV_8UC3, cv::Scalar(40, 90, 160));
  for (int i = 0; i < 2; ++i) {
    cv::namedWindow(names[i], cv::WINDOW_NORMAL | cv::WINDOW_FREERATIO | cv::WINDOW_GUI_NORMAL);
    cv::resizeWindow(names[i], kPanel.width, kPanel.height);
    cv::moveWindow(names[i], i * kPanel.width, 0);
  }
  for (auto _ : state) {
    cv::imshow(names[0], frame);
    cv::imshow(names[1], frame);
    cv::waitKey(1);
  }
  for (const char* n : names) cv::destroyWindow(n);
  cv::waitKey(1);
  state.SetLabel("imshow x2 + waitKey(1), for comparison with BM_PresentX11");
}
BENCHMARK(BM_PresentHighguiWaitKey)->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_AlignEncodePresentX11(benchmark::State& state) {
  std::string why;
  PanelGroup* g = x11_group(&why);
  if (g == nullptr) return state.SkipWithError(why.c_str());
  const int threads = static_cast<int>(state.range(0));
  Result<OutputPipeline> p = OutputPipeline::create(two_panels(threads, DitherMode::kNone));
  const std::vector<cv::Mat> layers = layer_images();
  std::vector<cv::Mat> encoded;
  uint64_t frame = 0;
  const uint64_t missed_before = g->stats().missed;
  for (auto _ : state) {
    Status s = p->process_frame(layers, frame++, encoded);
    Result<PresentInfo> info = g->present(encoded);
    if (!s.ok() || !info.ok()) return state.SkipWithError("frame failed");
  }
  state.counters["missed_60Hz_slots"] = static_cast<double>(g->stats().missed - missed_before);
  state.SetLabel("the whole display path, two 700x350 x11 panels, threads=" + std::to_string(threads));
}
BENCHMARK(BM_AlignEncodePresentX11)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace fro::display
