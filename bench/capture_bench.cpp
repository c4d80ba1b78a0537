// Per-frame CPU cost of the capture path that runs on every frame: decoding a raw buffer into the
// frame's cv::Mat (a copy, so the device buffer is requeued at once) and averaging for calibration.
#include <benchmark/benchmark.h>

#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "capture/frame_ops.h"
#include "capture/pixel_decode.h"

namespace {

using fro::capture::PixelFormat;

void BM_Decode(benchmark::State& state, PixelFormat format) {
  const int w = static_cast<int>(state.range(0)), h = static_cast<int>(state.range(1));
  std::vector<uint8_t> raw;
  if (format == PixelFormat::kMjpeg) {
    cv::Mat img(h, w, CV_8UC3);
    cv::randu(img, 0, 255);
    cv::GaussianBlur(img, img, cv::Size(9, 9), 3);  // camera-like content, not incompressible noise
    cv::imencode(".jpg", img, raw);
  } else {
    raw.resize(static_cast<size_t>(w) * h * fro::capture::raw_bytes_per_pixel(format));
    for (size_t i = 0; i < raw.size(); ++i) raw[i] = static_cast<uint8_t>(i * 7 + i / 977);
  }
  for (auto _ : state) {
    auto img = fro::capture::decode_pixels(format, raw.data(), raw.size(), w, h);
    if (!img.ok()) state.SkipWithError(img.status().to_string().c_str());
    benchmark::DoNotOptimize(img);
  }
  state.SetItemsProcessed(state.iterations());
  state.SetBytesProcessed(state.iterations() * static_cast<int64_t>(raw.size()));
}
BENCHMARK_CAPTURE(BM_Decode, Mono8, PixelFormat::kMono8)->Args({700, 350})->Args({1280, 720});
BENCHMARK_CAPTURE(BM_Decode, Mono16, PixelFormat::kMono16)->Args({1280, 720});
BENCHMARK_CAPTURE(BM_Decode, BayerRG8, PixelFormat::kBayerRG8)->Args({1280, 720});
BENCHMARK_CAPTURE(BM_Decode, RGB8, PixelFormat::kRgb8)->Args({1280, 720});
BENCHMARK_CAPTURE(BM_Decode, YUYV, PixelFormat::kYuyv)->Args({1280, 720});
BENCHMARK_CAPTURE(BM_Decode, MJPEG, PixelFormat::kMjpeg)->Args({1280, 720});

void BM_AverageMono16(benchmark::State& state) {
  cv::Mat frame(720, 1280, CV_16UC1);
  cv::randu(frame, 0, 65535);
  fro::capture::FrameAverager averager;
  for (auto _ : state) {
    fro::Status s = averager.add(frame);
    if (!s.ok()) state.SkipWithError(s.to_string().c_str());
  }
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_AverageMono16);

}  // namespace
