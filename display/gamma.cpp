#include "display/gamma.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

namespace fro::display {

namespace {

double clamp01(double v) { return v > 0.0 ? (v < 1.0 ? v : 1.0) : 0.0; }  // NaN -> 0

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// thresholds[c] (c = 1..255): the smallest float whose code is >= c, i.e. the first float at or
// above decode((c - 0.5) / 255). [0] is -inf and [256] +inf, so every lookup stays in range.
std::array<float, 257> make_thresholds(TransferFunction tf) {
  std::array<float, 257> t{};
  t[0] = -std::numeric_limits<float>::infinity();
  t[256] = std::numeric_limits<float>::infinity();
  for (int c = 1; c < 256; ++c) {
    const double exact = decode((c - 0.5) / 255.0, tf);
    float f = static_cast<float>(exact);
    if (static_cast<double>(f) < exact) f = std::nextafter(f, 2.0f);
    t[c] = f;
  }
  return t;
}

const std::array<float, 257>& thresholds_for(TransferFunction tf) {
  static const std::array<float, 257> kSrgb = make_thresholds(TransferFunction::kSrgb);
  static const std::array<float, 257> kGamma22 = make_thresholds(TransferFunction::kGamma22);
  static const std::array<float, 257> kLinear = make_thresholds(TransferFunction::kLinear);
  switch (tf) {
    case TransferFunction::kSrgb: return kSrgb;
    case TransferFunction::kGamma22: return kGamma22;
    case TransferFunction::kLinear: return kLinear;
  }
  return kSrgb;
}

float clamp01f(float v) { return v > 0.0f ? (v < 1.0f ? v : 1.0f) : 0.0f; }  // NaN -> 0

// Binary search over the thresholds: the reference every faster path must equal.
uint8_t code_by_search(float linear, const std::array<float, 257>& t) {
  const float v = clamp01f(linear);
  // The number of thresholds t[1..255] at or below v.
  const auto it = std::upper_bound(t.begin() + 1, t.begin() + 256, v);
  return static_cast<uint8_t>(it - (t.begin() + 1));
}

// 8x8 Bayer matrix (values 0..63).
constexpr uint8_t kBayer8[8][8] = {
    {0, 32, 8, 40, 2, 34, 10, 42},  {48, 16, 56, 24, 50, 18, 58, 26}, {12, 44, 4, 36, 14, 46, 6, 38},
    {60, 28, 52, 20, 62, 30, 54, 22}, {3, 35, 11, 43, 1, 33, 9, 41},  {51, 19, 59, 27, 49, 17, 57, 25},
    {15, 47, 7, 39, 13, 45, 5, 37},  {63, 31, 55, 23, 61, 29, 53, 21}};

uint32_t mix32(uint32_t x) {  // lowbias32 (Wellons): a fast hash with good avalanche
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}

}  // namespace

const char* transfer_function_name(TransferFunction tf) {
  switch (tf) {
    case TransferFunction::kSrgb: return "srgb";
    case TransferFunction::kGamma22: return "gamma2.2";
    case TransferFunction::kLinear: return "linear";
  }
  return "?";
}

Result<TransferFunction> parse_transfer_function(const std::string& text, const std::string& what) {
  const std::string t = lower(text);
  if (t == "srgb") return TransferFunction::kSrgb;
  if (t == "gamma2.2" || t == "gamma22" || t == "2.2") return TransferFunction::kGamma22;
  if (t == "linear") return TransferFunction::kLinear;
  return InvalidArgument(what + ": '" + text + "' is not a transfer function (expected srgb, gamma2.2 or linear)");
}

double encode(double linear, TransferFunction tf) {
  const double l = clamp01(linear);
  switch (tf) {
    case TransferFunction::kSrgb:  // 1.055 - 0.055 is not 1 in double; keep the white point exact
      return l <= 0.0031308 ? 12.92 * l : l == 1.0 ? 1.0 : 1.055 * std::pow(l, 1.0 / 2.4) - 0.055;
    case TransferFunction::kGamma22: return std::pow(l, 1.0 / 2.2);
    case TransferFunction::kLinear: return l;
  }
  return l;
}

double decode(double encoded, TransferFunction tf) {
  const double v = clamp01(encoded);
  switch (tf) {
    case TransferFunction::kSrgb: return v <= 0.04045 ? v / 12.92 : v == 1.0 ? 1.0 : std::pow((v + 0.055) / 1.055, 2.4);
    case TransferFunction::kGamma22: return std::pow(v, 2.2);
    case TransferFunction::kLinear: return v;
  }
  return v;
}

uint8_t encode_8bit(float linear, TransferFunction tf) { return code_by_search(linear, thresholds_for(tf)); }

float decode_8bit(uint8_t code, TransferFunction tf) { return static_cast<float>(decode(code / 255.0, tf)); }

std::array<float, 256> decode_table(TransferFunction tf) {
  std::array<float, 256> t{};
  for (int c = 0; c < 256; ++c) t[c] = decode_8bit(static_cast<uint8_t>(c), tf);
  return t;
}

const char* dither_mode_name(DitherMode mode) {
  switch (mode) {
    case DitherMode::kNone: return "none";
    case DitherMode::kOrdered: return "ordered";
    case DitherMode::kNoise: return "noise";
  }
  return "?";
}

Result<DitherMode> parse_dither_mode(const std::string& text, const std::string& what) {
  const std::string t = lower(text);
  if (t == "none" || t == "off") return DitherMode::kNone;
  if (t == "ordered" || t == "bayer") return DitherMode::kOrdered;
  if (t == "noise" || t == "random") return DitherMode::kNoise;
  return InvalidArgument(what + ": '" + text + "' is not a dither mode (expected none, ordered or noise)");
}

Encoder::Encoder(TransferFunction tf, DitherMode dither)
    : tf_(tf), dither_(dither), thresholds_(thresholds_for(tf)), decode_(decode_table(tf)) {
  // Tables are indexed by u = sqrt(L): in that domain the bins are narrower than the spacing of the
  // code thresholds for all three transfer functions (gamma 2.2 crowds its first codes below
  // L = 1e-5), so one step of correction up or down makes a lookup exact.
  code_table_.resize(kTableSize);
  for (int i = 0; i < kTableSize; ++i) {
    const double u = static_cast<double>(i) / (kTableSize - 1);
    code_table_[i] = code_by_search(static_cast<float>(u * u), thresholds_);
  }
  encoded_table_.resize(kTableSize + 1);
  for (int i = 0; i <= kTableSize; ++i) {
    const double u = std::min(1.0, static_cast<double>(i) / (kTableSize - 1));
    encoded_table_[i] = static_cast<float>(255.0 * encode(u * u, tf));
  }
}

uint8_t Encoder::encode_exact(float linear) const {
  const float v = clamp01f(linear);
  int c = code_table_[static_cast<int>(std::sqrt(v) * static_cast<float>(kTableSize - 1))];
  // The table holds the code of the bin's lower edge; float rounding of sqrt(v) * 65535 may land
  // one bin off, so correct by one threshold either way (tests check this against the search).
  c += v >= thresholds_[c + 1];
  c -= v < thresholds_[c];
  return static_cast<uint8_t>(c);
}

void Encoder::encode_row(const float* linear, int count, uint8_t* out, int out_step, int x0, int y, int channel,
                         uint64_t frame) const {
  if (dither_ == DitherMode::kNone) {
    for (int i = 0; i < count; ++i) out[i * out_step] = encode_exact(linear[i]);
    return;
  }
  const float* table = encoded_table_.data();
  // The tile shifts every frame; over 64 frames each pixel meets all 64 thresholds once.
  const int phase = static_cast<int>(frame & 63);
  const int bayer_dx = (3 * (phase & 7) + 5 * channel) & 7, bayer_dy = (5 * (phase >> 3) + 3 * channel) & 7;
  const uint8_t* bayer_row = kBayer8[(y + bayer_dy) & 7];
  const uint32_t row_seed = mix32(static_cast<uint32_t>(y) * 0x9e3779b9U ^ static_cast<uint32_t>(channel) * 0x85ebca6bU ^
                                  mix32(static_cast<uint32_t>(frame) ^ static_cast<uint32_t>(frame >> 32) * 0xc2b2ae35U));
  for (int i = 0; i < count; ++i) {
    const float pos = std::sqrt(clamp01f(linear[i])) * static_cast<float>(kTableSize - 1);
    const int j = static_cast<int>(pos);
    const float e = table[j] + (pos - static_cast<float>(j)) * (table[j + 1] - table[j]);
    const int x = x0 + i;
    float t;
    if (dither_ == DitherMode::kOrdered) t = (bayer_row[(x + bayer_dx) & 7] + 0.5f) * (1.0f / 64.0f);
    else t = static_cast<float>(mix32(row_seed ^ (static_cast<uint32_t>(x) * 0x27d4eb2fU)) >> 8) * (1.0f / 16777216.0f);
    const int c = static_cast<int>(e + t);  // e + t >= 0, so truncation is floor
    out[i * out_step] = static_cast<uint8_t>(c > 255 ? 255 : c);
  }
}

Result<cv::Mat> Encoder::encode_image(const cv::Mat& linear, uint64_t frame) const {
  if (linear.empty()) return InvalidArgument("encode_image: the image is empty");
  if (linear.depth() != CV_32F || (linear.channels() != 1 && linear.channels() != 3))
    return InvalidArgument("encode_image: expected CV_32FC1 or CV_32FC3 linear light, got type " + std::to_string(linear.type()));
  const int ch = linear.channels();
  cv::Mat out(linear.size(), CV_8UC(ch));
  for (int y = 0; y < linear.rows; ++y) {
    const float* in = linear.ptr<float>(y);
    uint8_t* o = out.ptr<uint8_t>(y);
    if (ch == 1) {
      encode_row(in, linear.cols, o, 1, 0, y, 0, frame);
    } else {
      // Deinterleave through a small buffer so each channel keeps its own dither phase.
      std::vector<float> plane(linear.cols);
      for (int c = 0; c < 3; ++c) {
        for (int x = 0; x < linear.cols; ++x) plane[x] = in[3 * x + c];
        encode_row(plane.data(), linear.cols, o + c, 3, 0, y, c, frame);
      }
    }
  }
  return out;
}

Result<cv::Mat> Encoder::decode_image(const cv::Mat& encoded) const {
  if (encoded.empty() || encoded.depth() != CV_8U || (encoded.channels() != 1 && encoded.channels() != 3))
    return InvalidArgument("decode_image: expected a non-empty CV_8UC1 or CV_8UC3 image, got type " + std::to_string(encoded.type()));
  cv::Mat out(encoded.size(), CV_32FC(encoded.channels()));
  const int n = encoded.cols * encoded.channels();
  for (int y = 0; y < encoded.rows; ++y) {
    const uint8_t* in = encoded.ptr<uint8_t>(y);
    float* o = out.ptr<float>(y);
    for (int i = 0; i < n; ++i) o[i] = decode_[in[i]];
  }
  return out;
}

}  // namespace fro::display
