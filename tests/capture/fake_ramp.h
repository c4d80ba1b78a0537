// The image Aravis's fake camera draws (arv_fake_camera_diagonal_ramp): pixel (x, y) of frame `id` is
// ((x + y + id) mod 255) * scale, clamped to 8 bits, with scale = 1 + gain + log10(exposure_us / 10000).
// In Mono16 it is ((x + y + id) * 256 mod 65535) * scale, clamped to 16 bits (measured on 0.8.26).
#pragma once

#include <cmath>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

namespace fro::capture::testing {

inline int ramp_value(int x, int y, uint64_t frame_id, double scale = 1.0) {
  const double v = static_cast<double>((static_cast<uint64_t>(x + y) + frame_id) % 255) * scale;
  return v < 0 ? 0 : v > 255 ? 255 : static_cast<int>(v);
}

inline int ramp_value16(int x, int y, uint64_t frame_id, double scale = 1.0) {
  const double v = static_cast<double>(((static_cast<uint64_t>(x + y) + frame_id) * 256) % 65535) * scale;
  return v < 0 ? 0 : v > 65535 ? 65535 : static_cast<int>(v);
}

// Number of pixels that differ from the ramp (CV_8UC1 Mono8 or CV_16UC1 Mono16).
inline int ramp_mismatches(const cv::Mat& image, uint64_t frame_id, double scale = 1.0) {
  int bad = 0;
  for (int y = 0; y < image.rows; ++y)
    for (int x = 0; x < image.cols; ++x) {
      if (image.depth() == CV_16U) {
        if (image.at<uint16_t>(y, x) != ramp_value16(x, y, frame_id, scale)) ++bad;
      } else if (image.at<uint8_t>(y, x) != ramp_value(x, y, frame_id, scale)) {
        ++bad;
      }
    }
  return bad;
}

}  // namespace fro::capture::testing
