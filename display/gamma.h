// Gamma (transfer function) and 8-bit encoding of linear-light images for the panels, with
// optional dithering. The encode and decode functions are public so that the simulated panels
// (sim/) decode exactly what display/ encodes.
//
// The default transfer function is sRGB (IEC 61966-2-1, piecewise):
//   encode(L) = 12.92 L                      for L <= 0.0031308
//             = 1.055 L^(1/2.4) - 0.055      otherwise
//   decode(V) = V / 12.92                    for V <= 0.04045
//             = ((V + 0.055) / 1.055)^2.4    otherwise
// kGamma22 is the pure power V = L^(1/2.2); kLinear is V = L. Linear input is clamped to [0, 1]
// (NaN counts as 0). An 8-bit code is c = round(255 encode(L)) without dithering; decoding a code is
// decode(c / 255).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::display {

enum class TransferFunction { kSrgb, kGamma22, kLinear };

// "srgb", "gamma2.2", "linear".
const char* transfer_function_name(TransferFunction tf);
Result<TransferFunction> parse_transfer_function(const std::string& text, const std::string& what);

// Continuous transfer functions on [0, 1] (inputs outside are clamped).
double encode(double linear, TransferFunction tf);
double decode(double encoded, TransferFunction tf);

// The 8-bit code for a linear value, without dithering, and the linear value of a code.
uint8_t encode_8bit(float linear, TransferFunction tf);
float decode_8bit(uint8_t code, TransferFunction tf);
// The 256 linear values of the codes: what a panel that decodes with `tf` emits for each code.
std::array<float, 256> decode_table(TransferFunction tf);

enum class DitherMode {
  kNone,     // round to the nearest code
  kOrdered,  // 8x8 Bayer thresholds, shifted each frame: mean code over a tile = 255 encode(L)
  kNoise,    // uniform thresholds from a hash of (x, y, channel, frame): unbiased, no pattern
};
const char* dither_mode_name(DitherMode mode);
Result<DitherMode> parse_dither_mode(const std::string& text, const std::string& what);

// Encodes linear float samples to 8-bit codes quickly, exactly as encode_8bit() without
// dithering (AVX2: a fast evaluation of 255 encode(L), measured within 3.1e-5 code for sRGB and
// 2.2e-4 for gamma 2.2, rounded, with the exact table lookup wherever a value lies within 1e-3 of
// a half code). With dithering, c = floor(255 encode(L) + t) for a threshold t in [0, 1), so the
// expected code is 255 encode(L) to within that evaluation error (the scalar tail of a row
// interpolates a table of sqrt(L), within about 0.01 code).
class Encoder {
 public:
  explicit Encoder(TransferFunction tf = TransferFunction::kSrgb, DitherMode dither = DitherMode::kNone);

  TransferFunction transfer_function() const { return tf_; }
  DitherMode dither() const { return dither_; }

  // One row of samples; `x0, y, channel, frame` place it in the dither pattern. `out_step` is the
  // distance in bytes between output codes (1 for planes, 3 for interleaved BGR).
  void encode_row(const float* linear, int count, uint8_t* out, int out_step, int x0, int y, int channel,
                  uint64_t frame) const;
  // A whole CV_32FC1 or CV_32FC3 image in [0, 1] to CV_8UC1 / CV_8UC3 (channel order kept).
  Result<cv::Mat> encode_image(const cv::Mat& linear, uint64_t frame = 0) const;
  // A CV_8UC1 / CV_8UC3 image back to linear CV_32F.
  Result<cv::Mat> decode_image(const cv::Mat& encoded) const;

 private:
  uint8_t encode_exact(float linear) const;

  void encode_plain(const float* linear, int count, uint8_t* out) const;
  void encode_ordered(const float* linear, int count, uint8_t* out, int x0, int y, int channel, uint64_t frame) const;
  void encode_noise(const float* linear, int count, uint8_t* out, int x0, int y, int channel, uint64_t frame) const;
  float encoded_value(float linear) const;  // 255 encode(L) from the table

  TransferFunction tf_;
  DitherMode dither_;
  // Tables are indexed by u = sqrt(L): in that domain the code thresholds of all three transfer
  // functions lie at least 1/510 apart, so bins of 1/1023 hold at most one threshold each.
  static constexpr int kCodeBins = 1024;
  static constexpr int kEncodedBins = 4096;
  std::vector<int32_t> code_table_;      // code at the lower edge of each bin of sqrt(L)
  std::array<float, 257> thresholds_{};  // thresholds_[c]: smallest linear value with code >= c
  std::vector<float> encoded_table_;     // 255 encode(L) at the bin edges of sqrt(L)
  std::array<float, 256> decode_{};
  // sRGB's power segment on the vector path: L = m 2^-k (m in [1, 2)), so
  // 255 (1.055 L^(1/2.4) - 0.055) = srgb_scale_[k - 1] P(2m - 3) - 0.055 * 255, with P a degree-8
  // Chebyshev fit of m^(1/2.4) (error under 1e-6) and k in 1..9 above the knee.
  std::array<float, 9> srgb_poly_{};
  std::array<float, 9> srgb_scale_{};
};

}  // namespace fro::display
