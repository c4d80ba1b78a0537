#include "display/output_pipeline.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#ifdef _OPENMP
#include <omp.h>
#endif

namespace fro::display {

namespace {

// One axis of the separable warp: output coordinate i samples the source line at
// k + (i - k - offset) / scale, bilinearly, zero beyond the line's ends.
AxisSamples make_axis(double scale, double offset, int n) {
  AxisSamples a;
  a.index.resize(n);
  a.w0.resize(n);
  a.w1.resize(n);
  const double k = (n - 1) / 2.0;
  for (int i = 0; i < n; ++i) {
    const double src = k + (i - k - offset) / scale;
    const double lo = std::floor(src);
    const double f = src - lo;
    if (lo < -1 || lo > n - 1) {  // both samples outside: black
      a.index[i] = 0;
      a.w0[i] = a.w1[i] = 0;
      continue;
    }
    a.index[i] = static_cast<int>(lo) + 1;  // in the zero-padded line: padded[j + 1] = line[j]
    a.w0[i] = static_cast<float>(1 - f);
    a.w1[i] = static_cast<float>(f);
  }
  return a;
}

void reverse_axis(AxisSamples& a) {
  std::reverse(a.index.begin(), a.index.end());
  std::reverse(a.w0.begin(), a.w0.end());
  std::reverse(a.w1.begin(), a.w1.end());
}

// Per-thread buffers of one warp of one channel: the padded source row and two cached rows of
// the horizontal pass (the vertical pass blends two of them per output row).
struct RowCache {
  std::vector<float> padded;
  std::vector<float> rows[2];
  int row_of[2] = {-2, -2};  // the padded source row index each slot holds
};

// The horizontal pass of padded source row `r` (0 and H+1 are the zero rows) into `out`.
void horizontal(const cv::Mat& src, int plane, int r, const AxisSamples& ax, RowCache& cache, float* out) {
  const int w = src.cols, ch = src.channels();
  const int n = static_cast<int>(ax.index.size());
  if (r <= 0 || r > src.rows) {
    std::fill(out, out + n, 0.0f);
    return;
  }
  float* pad = cache.padded.data();
  const float* in = src.ptr<float>(r - 1) + plane;
  pad[0] = 0.0f;
  pad[w + 1] = 0.0f;
  for (int x = 0; x < w; ++x) pad[x + 1] = in[x * ch];
  const int* idx = ax.index.data();
  const float* w0 = ax.w0.data();
  const float* w1 = ax.w1.data();
#pragma omp simd
  for (int i = 0; i < n; ++i) out[i] = w0[i] * pad[idx[i]] + w1[i] * pad[idx[i] + 1];
}

const float* cached_row(const cv::Mat& src, int plane, int r, int keep, const AxisSamples& ax, RowCache& cache) {
  for (int s = 0; s < 2; ++s)
    if (cache.row_of[s] == r) return cache.rows[s].data();
  const int slot = cache.row_of[0] == keep ? 1 : 0;  // never evict the other row this output needs
  horizontal(src, plane, r, ax, cache, cache.rows[slot].data());
  cache.row_of[slot] = r;
  return cache.rows[slot].data();
}

}  // namespace

ChannelWarp make_channel_warp(const ChannelAlignment& alignment, cv::Size size) {
  ChannelWarp w;
  w.x = make_axis(alignment.scale.x, alignment.offset.x, size.width);
  w.y = make_axis(alignment.scale.y, alignment.offset.y, size.height);
  w.identity = alignment.is_identity();
  return w;
}

Status validate(const OutputPipelineOptions& options) {
  if (options.panels.empty()) return InvalidArgument("output pipeline: no panels (need one PanelOutputConfig per layer)");
  for (size_t i = 0; i < options.panels.size(); ++i) {
    const std::string what = "panels[" + std::to_string(i) + "]";
    const cv::Size s = options.panels[i].size;
    if (s.width <= 0 || s.height <= 0 || s.width > 16384 || s.height > 16384)
      return InvalidArgument(what + ".size: must be within 1..16384 px per side, got " + std::to_string(s.width) + "x" +
                             std::to_string(s.height));
    FRO_RETURN_IF_ERROR(validate(options.panels[i].alignment, what + ".alignment"));
  }
  if (options.threads < 0 || options.threads > 256)
    return InvalidArgument("output pipeline: threads must be in 0..256, got " + std::to_string(options.threads));
  return Status::Ok();
}

OutputPipeline::OutputPipeline(OutputPipelineOptions options)
    : options_(std::move(options)), encoder_(options_.transfer, options_.dither), warps_(options_.panels.size()) {}

Result<OutputPipeline> OutputPipeline::create(OutputPipelineOptions options) {
  FRO_RETURN_IF_ERROR(validate(options));
  OutputPipeline p(std::move(options));
  for (size_t i = 0; i < p.layer_count(); ++i) FRO_RETURN_IF_ERROR(p.set_alignment(i, p.options_.panels[i].alignment));
  return p;
}

Status OutputPipeline::set_alignment(size_t layer, const LayerAlignment& alignment) {
  if (layer >= layer_count())
    return InvalidArgument("set_alignment: layer " + std::to_string(layer) + " does not exist (the pipeline has " +
                           std::to_string(layer_count()) + ")");
  FRO_RETURN_IF_ERROR(validate(alignment, "layer " + std::to_string(layer) + " alignment"));
  PanelOutputConfig& panel = options_.panels[layer];
  panel.alignment = alignment;
  for (Channel c : kChannels) {
    ChannelWarp w = make_channel_warp(alignment[c], panel.size);
    // The flip is folded into the sample tables: panel column X shows viewer column W - 1 - X.
    if (panel.mirror_x) reverse_axis(w.x);
    if (panel.mirror_y) reverse_axis(w.y);
    warps_[layer][bgr_index(c)] = std::move(w);
  }
  return Status::Ok();
}

Status OutputPipeline::set_alignment(const ColorAlignment& alignment) {
  if (alignment.layers.size() != layer_count())
    return InvalidArgument("set_alignment: the alignment has " + std::to_string(alignment.layers.size()) +
                           " layers, the pipeline " + std::to_string(layer_count()));
  FRO_RETURN_IF_ERROR(validate(alignment, "alignment"));
  for (size_t i = 0; i < layer_count(); ++i) FRO_RETURN_IF_ERROR(set_alignment(i, alignment.layers[i]));
  return Status::Ok();
}

Status OutputPipeline::check_input(size_t layer, const cv::Mat& linear) const {
  if (layer >= layer_count())
    return InvalidArgument("layer " + std::to_string(layer) + " does not exist (the pipeline has " + std::to_string(layer_count()) + ")");
  const cv::Size want = options_.panels[layer].size;
  if (linear.type() != CV_32FC3 && linear.type() != CV_32FC1)
    return InvalidArgument("layer " + std::to_string(layer) + ": expected CV_32FC3 (BGR) or CV_32FC1 linear light, got type " +
                           std::to_string(linear.type()));
  if (linear.size() != want)
    return InvalidArgument("layer " + std::to_string(layer) + ": image is " + std::to_string(linear.cols) + "x" +
                           std::to_string(linear.rows) + ", the panel " + std::to_string(want.width) + "x" +
                           std::to_string(want.height));
  return Status::Ok();
}

namespace {

// Rows [y_begin, y_end) of one layer: all three channels warped, flipped, and either encoded into
// the interleaved BGR `codes` or written as floats into `floats` (CV_32FC3).
void run_band(const cv::Mat& src, const std::array<ChannelWarp, 3>& warps, const Encoder& encoder, uint64_t frame,
              int y_begin, int y_end, cv::Mat* codes, cv::Mat* floats) {
  const int w = src.cols;
  const bool grey = src.channels() == 1;
  std::vector<float> blended(w);
  for (int plane = 0; plane < 3; ++plane) {
    const ChannelWarp& warp = warps[plane];
    RowCache cache;
    cache.padded.resize(w + 2);
    cache.rows[0].resize(w);
    cache.rows[1].resize(w);
    const int src_plane = grey ? 0 : plane;
    for (int y = y_begin; y < y_end; ++y) {
      const int r = warp.y.index[y];
      const float v0 = warp.y.w0[y], v1 = warp.y.w1[y];
      float* out = blended.data();
      if (v0 == 0.0f && v1 == 0.0f) {
        std::fill(out, out + w, 0.0f);
      } else if (v1 == 0.0f) {
        const float* a = cached_row(src, src_plane, r, -2, warp.x, cache);
#pragma omp simd
        for (int x = 0; x < w; ++x) out[x] = v0 * a[x];
      } else {
        const float* a = cached_row(src, src_plane, r, r + 1, warp.x, cache);
        const float* b = cached_row(src, src_plane, r + 1, r, warp.x, cache);
#pragma omp simd
        for (int x = 0; x < w; ++x) out[x] = v0 * a[x] + v1 * b[x];
      }
      if (codes) {
        encoder.encode_row(out, w, codes->ptr<uint8_t>(y) + plane, 3, 0, y, plane, frame);
      } else {
        float* f = floats->ptr<float>(y) + plane;
        for (int x = 0; x < w; ++x) f[3 * x] = out[x];
      }
    }
  }
}

}  // namespace

Result<cv::Mat> OutputPipeline::align(size_t layer, const cv::Mat& linear) const {
  FRO_RETURN_IF_ERROR(check_input(layer, linear));
  cv::Mat out(linear.size(), CV_32FC3);
  run_band(linear, warps_[layer], encoder_, 0, 0, linear.rows, nullptr, &out);
  return out;
}

Status OutputPipeline::process(size_t layer, const cv::Mat& linear, uint64_t frame_index, cv::Mat& encoded_bgr8) const {
  FRO_RETURN_IF_ERROR(check_input(layer, linear));
  encoded_bgr8.create(linear.size(), CV_8UC3);
  run_band(linear, warps_[layer], encoder_, frame_index, 0, linear.rows, &encoded_bgr8, nullptr);
  return Status::Ok();
}

Status OutputPipeline::process_frame(const std::vector<cv::Mat>& layers, uint64_t frame_index, std::vector<cv::Mat>& encoded) const {
  if (layers.size() != layer_count())
    return InvalidArgument("process_frame: got " + std::to_string(layers.size()) + " layer images for " +
                           std::to_string(layer_count()) + " panels");
  for (size_t i = 0; i < layers.size(); ++i) FRO_RETURN_IF_ERROR(check_input(i, layers[i]));
  encoded.resize(layers.size());
  for (size_t i = 0; i < layers.size(); ++i) encoded[i].create(layers[i].size(), CV_8UC3);
  // Bands of rows, several per layer, so two or more threads share the work evenly; a band costs
  // one extra horizontal row at its start.
  constexpr int kBandsPerLayer = 4;
  const int tasks = static_cast<int>(layers.size()) * kBandsPerLayer;
#ifdef _OPENMP
  const int threads = options_.threads > 0 ? options_.threads : omp_get_max_threads();
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
#endif
  for (int t = 0; t < tasks; ++t) {
    const size_t layer = static_cast<size_t>(t / kBandsPerLayer);
    const int band = t % kBandsPerLayer, rows = layers[layer].rows;
    const int y0 = rows * band / kBandsPerLayer, y1 = rows * (band + 1) / kBandsPerLayer;
    run_band(layers[layer], warps_[layer], encoder_, frame_index, y0, y1, &encoded[layer], nullptr);
  }
  return Status::Ok();
}

}  // namespace fro::display
