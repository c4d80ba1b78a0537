// Everything between a solved layer image (linear light) and the bytes its panel shows:
//   1. the per-colour alignment warp (docs/ALIGNMENT.md): bilinear, zero outside the image;
//   2. the panel's mirror flip (the beam splitter mirrors one panel);
//   3. the transfer function and 8-bit encoding (display/gamma.h), with optional dithering.
// The warp's sample positions and weights are computed once per alignment (it is separable: a
// scale and an offset per axis), so a frame costs two passes of multiply-adds per channel.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "display/alignment.h"
#include "display/gamma.h"

namespace fro::display {

struct PanelOutputConfig {
  cv::Size size{700, 350};
  bool mirror_x = false;  // flip left-right on the way to the panel
  bool mirror_y = false;  // flip top-bottom
  LayerAlignment alignment;
};

struct OutputPipelineOptions {
  std::vector<PanelOutputConfig> panels;  // one per layer, in layer order
  TransferFunction transfer = TransferFunction::kSrgb;
  DitherMode dither = DitherMode::kNone;
  // OpenMP threads for a frame (0: OpenMP's default). Two: on the idle 2-core machine they bring
  // align + encode + present of two 700 x 350 panels from 4.8 ms to 2.7 ms a frame, under the 4 ms
  // the display may take (docs/BENCHMARKS.md). On an oversubscribed machine one thread is faster
  // (OpenMP's spinning barriers compete with every other process): set 1 there.
  int threads = 2;
};
Status validate(const OutputPipelineOptions& options);

// The precomputed separable bilinear warp of one channel of one panel.
struct AxisSamples {
  std::vector<int> index;  // first of the two source samples, in a zero-padded line (source + 1)
  std::vector<float> w0, w1;
  // Stretches of output [begin, end) where index = i + shift: there the pass reads the source
  // contiguously and vectorizes (a scale near 1 gives a few long runs per line).
  struct Run {
    int begin, end, shift;
  };
  std::vector<Run> runs;
};
struct ChannelWarp {
  AxisSamples x, y;  // x in viewer order; the mirror flips are applied by the pipeline
  bool identity = false;
};

class OutputPipeline {
 public:
  static Result<OutputPipeline> create(OutputPipelineOptions options);

  const OutputPipelineOptions& options() const { return options_; }
  size_t layer_count() const { return options_.panels.size(); }

  // Replaces a layer's alignment (recomputes its warp; validated first, nothing changes on error).
  Status set_alignment(size_t layer, const LayerAlignment& alignment);
  Status set_alignment(const ColorAlignment& alignment);

  // Aligns and flips one layer image (CV_32FC3 BGR or CV_32FC1 grey, linear, the panel's size)
  // without encoding: CV_32FC3 linear, what the panel should emit. For checks and the sim.
  Result<cv::Mat> align(size_t layer, const cv::Mat& linear) const;
  // Aligns, flips and encodes one layer into `encoded_bgr8` (CV_8UC3, reallocated if needed).
  Status process(size_t layer, const cv::Mat& linear, uint64_t frame_index, cv::Mat& encoded_bgr8) const;
  // All layers of a frame (OpenMP over layers and rows).
  Status process_frame(const std::vector<cv::Mat>& layers, uint64_t frame_index, std::vector<cv::Mat>& encoded) const;

 private:
  explicit OutputPipeline(OutputPipelineOptions options);
  Status check_input(size_t layer, const cv::Mat& linear) const;
  // The warped, flipped channel `plane` (0 b, 1 g, 2 r) of `linear` into `out` (float rows) or
  // encoded into `codes` (interleaved BGR, step 3).
  void warp_channel(size_t layer, int plane, const cv::Mat& linear, cv::Mat* out_float, cv::Mat* out_codes,
                    uint64_t frame_index) const;

  OutputPipelineOptions options_;
  Encoder encoder_;
  std::vector<std::array<ChannelWarp, 3>> warps_;  // [layer][plane], plane in BGR order
};

// The warp for `alignment` of a `size` image: exposed for tests and for the sim, which models the
// optics with the same separable bilinear resampling.
ChannelWarp make_channel_warp(const ChannelAlignment& alignment, cv::Size size);

}  // namespace fro::display
