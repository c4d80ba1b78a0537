#include "display/output_pipeline.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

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
  for (int i = 0; i < n;) {
    const int shift = a.index[i] - i;
    int end = i + 1;
    while (end < n && a.index[end] - end == shift) ++end;
    a.runs.push_back({i, end, shift});
    i = end;
  }
  return a;
}

void reverse_axis(AxisSamples& a) {
  std::reverse(a.index.begin(), a.index.end());
  std::reverse(a.w0.begin(), a.w0.end());
  std::reverse(a.w1.begin(), a.w1.end());
  a.runs.clear();  // reversed axes are only ever read by index (the vertical pass)
}

// The source rows of one band, deinterleaved into zero-padded planes: padded row r (source row
// r - 1; rows 0 and H + 1 are black) lives at plane row r - first_row, padded column j + 1 holds
// source column j.
struct PaddedBand {
  int first_row = 0, last_row = -1;  // padded row indices held
  cv::Mat planes[3];                 // CV_32FC1, (last - first + 1) x (W + 2); one plane for grey input
  const float* row(int plane, int r) const { return planes[plane].ptr<float>(r - first_row); }
};

PaddedBand pad_band(const cv::Mat& src, const std::array<ChannelWarp, 3>& warps, int y_begin, int y_end) {
  PaddedBand band;
  int lo = std::numeric_limits<int>::max(), hi = std::numeric_limits<int>::min();
  for (const ChannelWarp& w : warps)
    for (int y = y_begin; y < y_end; ++y) {
      if (w.y.w0[y] == 0.0f && w.y.w1[y] == 0.0f) continue;
      lo = std::min(lo, w.y.index[y]);
      hi = std::max(hi, w.y.index[y] + 1);
    }
  if (lo > hi) return band;  // the whole band is black
  band.first_row = lo;
  band.last_row = hi;
  const int rows = hi - lo + 1, w = src.cols, planes = src.channels() == 1 ? 1 : 3;
  // Real source rows r0..r1 (padded indices) are split straight into the planes' interiors; only
  // the border columns and the rows beyond the image are zeroed.
  const int r0 = std::max(lo, 1), r1 = std::min(hi, src.rows);
  cv::Mat interior[3];
  for (int p = 0; p < planes; ++p) {
    cv::Mat& plane = band.planes[p];
    plane.create(rows, w + 2, CV_32FC1);
    plane.col(0).setTo(0);
    plane.col(w + 1).setTo(0);
    if (r0 > lo) plane.rowRange(0, std::min(rows, r0 - lo)).setTo(0);
    if (r1 < hi) plane.rowRange(std::max(0, r1 + 1 - lo), rows).setTo(0);
    if (r1 >= r0) interior[p] = plane(cv::Range(r0 - lo, r1 + 1 - lo), cv::Range(1, w + 1));
  }
  if (r1 < r0) return band;
  const cv::Mat rows_in = src.rowRange(r0 - 1, r1);
  if (planes == 1) rows_in.copyTo(interior[0]);
  else cv::split(rows_in, interior);  // writes into the views: same size and type, no reallocation
  return band;
}

// Two cached rows of the horizontal pass of one channel (the vertical pass blends two per row).
struct RowCache {
  std::vector<float> rows[2];
  int row_of[2] = {-2, -2};  // the padded source row each slot holds
};

// The horizontal pass of padded row `r` of `plane` into `out`.
void horizontal(const PaddedBand& band, int plane, int r, const AxisSamples& ax, float* out) {
  const float* pad = band.row(plane, r);
  const float* w0 = ax.w0.data();
  const float* w1 = ax.w1.data();
  for (const AxisSamples::Run& run : ax.runs) {
    const float* p = pad + run.shift;
#pragma omp simd
    for (int i = run.begin; i < run.end; ++i) out[i] = w0[i] * p[i] + w1[i] * p[i + 1];
  }
}

const float* cached_row(const PaddedBand& band, int plane, int r, int keep, const AxisSamples& ax, RowCache& cache) {
  for (int s = 0; s < 2; ++s)
    if (cache.row_of[s] == r) return cache.rows[s].data();
  const int slot = cache.row_of[0] == keep ? 1 : 0;  // never evict the other row this output needs
  horizontal(band, plane, r, ax, cache.rows[slot].data());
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
    // The vertical flip is folded into the row tables: panel row Y shows viewer row H - 1 - Y. The
    // horizontal one reverses each finished row, so the x pass keeps its contiguous runs.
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
void run_band(const cv::Mat& src, const std::array<ChannelWarp, 3>& warps, bool mirror_x, const Encoder& encoder,
              uint64_t frame, int y_begin, int y_end, cv::Mat* codes, cv::Mat* floats) {
  const int w = src.cols;
  const bool grey = src.channels() == 1;
  const PaddedBand band = pad_band(src, warps, y_begin, y_end);
  std::vector<float> blended(w), reversed(w);
  // Codes go to planes first (the encoder's vector path writes contiguous bytes), then one merge
  // interleaves the band into BGR.
  cv::Mat planes[3];
  if (codes)
    for (auto& p : planes) p.create(y_end - y_begin, w, CV_8UC1);
  for (int plane = 0; plane < 3; ++plane) {
    const ChannelWarp& warp = warps[plane];
    RowCache cache;
    cache.rows[0].resize(w);
    cache.rows[1].resize(w);
    const int src_plane = grey ? 0 : plane;
    for (int y = y_begin; y < y_end; ++y) {
      const int r = warp.y.index[y];
      const float v0 = warp.y.w0[y], v1 = warp.y.w1[y];
      const float* out = blended.data();
      if (warp.identity && v0 == 1.0f && v1 == 0.0f) {
        out = band.row(src_plane, r) + 1;  // an identity channel (often the reference) is the source row
      } else if (v0 == 0.0f && v1 == 0.0f) {
        std::fill(blended.begin(), blended.end(), 0.0f);
      } else if (v1 == 0.0f) {
        float* o = blended.data();
        const float* a = cached_row(band, src_plane, r, -2, warp.x, cache);
#pragma omp simd
        for (int x = 0; x < w; ++x) o[x] = v0 * a[x];
      } else {
        float* o = blended.data();
        const float* a = cached_row(band, src_plane, r, r + 1, warp.x, cache);
        const float* b = cached_row(band, src_plane, r + 1, r, warp.x, cache);
#pragma omp simd
        for (int x = 0; x < w; ++x) o[x] = v0 * a[x] + v1 * b[x];
      }
      if (mirror_x) {
        float* flipped = reversed.data();
#pragma omp simd
        for (int x = 0; x < w; ++x) flipped[x] = out[w - 1 - x];
        out = flipped;
      }
      if (codes) {
        encoder.encode_row(out, w, planes[plane].ptr<uint8_t>(y - y_begin), 1, 0, y, plane, frame);
      } else {
        float* f = floats->ptr<float>(y) + plane;
        for (int x = 0; x < w; ++x) f[3 * x] = out[x];
      }
    }
  }
  if (codes && y_end > y_begin) {
    cv::Mat rows = codes->rowRange(y_begin, y_end);
    cv::merge(planes, 3, rows);
  }
}

}  // namespace

Result<cv::Mat> OutputPipeline::align(size_t layer, const cv::Mat& linear) const {
  FRO_RETURN_IF_ERROR(check_input(layer, linear));
  cv::Mat out(linear.size(), CV_32FC3);
  run_band(linear, warps_[layer], options_.panels[layer].mirror_x, encoder_, 0, 0, linear.rows, nullptr, &out);
  return out;
}

Status OutputPipeline::process(size_t layer, const cv::Mat& linear, uint64_t frame_index, cv::Mat& encoded_bgr8) const {
  FRO_RETURN_IF_ERROR(check_input(layer, linear));
  encoded_bgr8.create(linear.size(), CV_8UC3);
  run_band(linear, warps_[layer], options_.panels[layer].mirror_x, encoder_, frame_index, 0, linear.rows, &encoded_bgr8, nullptr);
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
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads) if (threads > 1)
#endif
  for (int t = 0; t < tasks; ++t) {
    const size_t layer = static_cast<size_t>(t / kBandsPerLayer);
    const int band = t % kBandsPerLayer, rows = layers[layer].rows;
    const int y0 = rows * band / kBandsPerLayer, y1 = rows * (band + 1) / kBandsPerLayer;
    run_band(layers[layer], warps_[layer], options_.panels[layer].mirror_x, encoder_, frame_index, y0, y1, &encoded[layer], nullptr);
  }
  return Status::Ok();
}

}  // namespace fro::display
