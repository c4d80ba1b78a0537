// Frame arithmetic for calibration, independent of the backend: linear float conversion, averaging N
// frames (mean and per-pixel spread), and dark-frame subtraction.
//
// Images are linear light in [0, 1] (docs/ARCHITECTURE.md): CV_8U divides by 255, CV_16U by 65535.
#pragma once

#include <chrono>
#include <cstdint>

#include <opencv2/core.hpp>

#include "capture/camera.h"

namespace fro::capture {

// CV_8U / CV_16U / CV_32F, 1 or 3 channels -> CV_32FC1 / CV_32FC3 in [0, 1] (CV_32F is copied as is).
Result<cv::Mat> to_linear_float(const cv::Mat& image);

// The running mean and spread of frames that share one size and type (fixed by the first frame).
// Accumulates in double, so thousands of 16-bit frames lose nothing to rounding.
class FrameAverager {
 public:
  Status add(const cv::Mat& image);
  int count() const { return count_; }
  // Mean, CV_32FC1/CV_32FC3 in [0, 1]. FailedPrecondition before the first frame.
  Result<cv::Mat> mean() const;
  // Per-pixel standard deviation over the frames (population), same type as mean(); 0 for one frame.
  Result<cv::Mat> standard_deviation() const;

 private:
  cv::Mat sum_, sum_squares_;  // CV_64F, linear units
  int count_ = 0;
  int type_ = -1;
  cv::Size size_;
};

struct AverageOptions {
  int count = 16;                                  // frames to average, 1..10000
  std::chrono::milliseconds frame_timeout{2000};   // per grab
  int max_timeouts = 3;                            // grabs that may time out before the run fails
  bool software_trigger = false;                   // fire camera.trigger() before each grab
};
Status validate(const AverageOptions& options);

struct AverageSummary {
  cv::Mat mean;                // CV_32F in [0, 1]
  cv::Mat standard_deviation;  // per pixel, same type
  int frames = 0;
  uint64_t dropped = 0, incomplete = 0, timeouts = 0;  // during this run
  int64_t first_timestamp_ns = 0, last_timestamp_ns = 0;
};

// Grabs options.count frames from a started camera and averages them. A run that meets more than
// max_timeouts timeouts fails with a Timeout status that says how far it got.
Result<AverageSummary> capture_average(Camera& camera, const AverageOptions& options);

// max(image - dark, 0): both linear float (see to_linear_float) of one size and channel count.
// A 1-channel dark may be subtracted from a 3-channel image (a sensor's dark current is colourless).
Result<cv::Mat> subtract_dark(const cv::Mat& image, const cv::Mat& dark);

}  // namespace fro::capture
