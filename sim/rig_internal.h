// Internals shared by the sim's translation units (not part of the module's interface).
#pragma once

#include <array>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <vector>

#include <opencv2/core.hpp>

#include "capture/camera.h"
#include "sim/rig.h"

namespace fro::sim::internal {

// splitmix64: the seed expander for the truth and the per-frame noise streams.
inline uint64_t splitmix64(uint64_t& state) {
  uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// A layer as the renderer sees it: its panel's light, where its plane stands, and for each colour
// plane (BGR order) the affine map from the apparent position on the plane (nominal layer pixels)
// to the panel pixel that shows there.
struct RenderLayer {
  double depth_d = 1.0;                // true depth
  optics::ImageSampling sampling;      // nominal tangent sampling of the plane
  cv::Mat nits;                        // CV_32FC3 BGR, the panel's emitted light per pixel
  std::array<cv::Matx23d, 3> apparent_to_panel;  // [BGR plane]
};

// The camera's negotiated settings and stream state, shared by every handle of the rig's camera.
struct CameraState {
  std::mutex mutex;
  std::condition_variable triggered;
  double exposure_us = 10000.0;
  double gain_db = 0.0;
  capture::PixelFormat format = capture::PixelFormat::kMono8;
  cv::Rect region;
  capture::TriggerMode trigger = capture::TriggerMode::kFreeRun;
  std::string trigger_source = "Software";
  double focus_d = 1.0;
  int buffer_count = 8;
  bool started = false;
  uint64_t pending_triggers = 0;
  uint64_t next_frame_id = 1;
  capture::CaptureStats stats;
};

// The sensor's response to light, noise and quantisation: turns a luminance image (nits, CV_32FC3
// BGR) into a delivered frame image. Deterministic from (seed, frame_id).
struct ExposureSettings {
  double exposure_us = 10000.0;
  double gain_db = 0.0;
  capture::PixelFormat format = capture::PixelFormat::kMono8;
  cv::Point region_origin{0, 0};  // for the Bayer phase
};
cv::Mat expose(const cv::Mat& nits_bgr, const CameraTruth& camera, const ExposureSettings& settings, SensorKind sensor,
               uint64_t seed, uint64_t frame_id);
int bits_per_sample(capture::PixelFormat format);
double max_dn(capture::PixelFormat format);

// Renders the luminance reaching the sensor (nits, CV_32FC3 BGR) over `region` of the sensor.
cv::Mat render(const std::vector<RenderLayer>& layers, const optics::ViewerModel& camera,
               const optics::ImageSampling& sensor, const ViewState& view, const cv::Rect& region, RenderMode mode,
               int pupil_samples_per_side, int oversampling);

}  // namespace fro::sim::internal
