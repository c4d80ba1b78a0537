// The camera's sensor: light to electrons (exposure), photon and read noise, full-well and ADC
// clipping, gain, quantisation to 8 or 12 bits, the RGGB mosaic and its demosaicing.
#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "sim/rig_internal.h"

namespace fro::sim::internal {

int bits_per_sample(capture::PixelFormat format) { return format == capture::PixelFormat::kMono16 ? 12 : 8; }
double max_dn(capture::PixelFormat format) { return std::ldexp(1.0, bits_per_sample(format)) - 1.0; }

namespace {

// The noise stream of one sensor row of one frame: independent of the region, the thread and the
// order of capture, so a frame id always gets the same noise.
uint64_t row_seed(uint64_t seed, uint64_t frame_id, int row) {
  uint64_t s = seed * 0xD1B54A32D192ED03ull ^ (frame_id + 0x632BE59BD9B4E019ull);
  splitmix64(s);
  s ^= static_cast<uint64_t>(row) * 0x9E3779B97F4A7C15ull;
  const uint64_t out = splitmix64(s);
  return out ? out : 1;
}

}  // namespace

cv::Mat expose(const cv::Mat& nits_bgr, const CameraTruth& cam, const ExposureSettings& s, SensorKind sensor,
               uint64_t seed, uint64_t frame_id) {
  const double e_per_nit = s.exposure_us * 1e-6 * cam.electrons_per_nit_s;
  const double top = max_dn(s.format);
  const double dn_per_e = std::pow(10.0, s.gain_db / 20.0) * top / cam.full_well_e;
  const bool noisy = cam.photon_noise || cam.read_noise_e > 0;
  const bool wide = s.format == capture::PixelFormat::kMono16;
  const int rows = nits_bgr.rows, cols = nits_bgr.cols;
  cv::Mat raw(rows, cols, wide ? CV_16UC1 : CV_8UC1);
#pragma omp parallel
  {
    cv::Mat noise(1, 2 * (s.region_origin.x + cols), CV_32F);
#pragma omp for schedule(static)
    for (int r = 0; r < rows; ++r) {
      const int sensor_row = s.region_origin.y + r;
      if (noisy) {
        cv::RNG rng(row_seed(seed, frame_id, sensor_row));
        rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
      }
      const float* in = nits_bgr.ptr<float>(r);
      const float* z = noise.ptr<float>(0) + 2 * s.region_origin.x;
      for (int c = 0; c < cols; ++c) {
        double nits;
        if (sensor == SensorKind::kMono) {
          // A flat response over the panel's three primaries: white of L nits reads as L.
          nits = (in[3 * c] + in[3 * c + 1] + in[3 * c + 2]) / 3.0;
        } else {
          // RGGB: R at even row and column, B at odd row and column, G elsewhere (in sensor coordinates).
          const int sc = s.region_origin.x + c;
          const int plane = (sensor_row % 2 == 0) ? (sc % 2 == 0 ? 2 : 1) : (sc % 2 == 0 ? 1 : 0);
          nits = in[3 * c + plane];
        }
        double e = std::max(0.0, nits) * e_per_nit;
        if (noisy) {
          if (cam.photon_noise) e += std::sqrt(e) * z[2 * c];  // Poisson as a Gaussian of variance e
          e += cam.read_noise_e * z[2 * c + 1];
        }
        e = std::clamp(e, 0.0, cam.full_well_e);
        const double dn = std::min(top, std::nearbyint(e * dn_per_e));
        if (wide) raw.ptr<uint16_t>(r)[c] = static_cast<uint16_t>(dn);
        else raw.ptr<uint8_t>(r)[c] = static_cast<uint8_t>(dn);
      }
    }
  }
  if (sensor == SensorKind::kMono) return raw;
  // OpenCV names a mosaic by its second row's second and third pixels: RGGB is "BayerBG".
  cv::Mat bgr;
  cv::cvtColor(raw, bgr, cv::COLOR_BayerBG2BGR);
  return bgr;
}

}  // namespace fro::sim::internal
