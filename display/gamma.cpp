#include "display/gamma.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

#ifdef __AVX2__
#include <immintrin.h>
#endif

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

#ifdef __AVX2__
// log2 of positive normal floats: exponent plus 2 atanh((m - 1) / (m + 1)) / ln 2 for the
// mantissa m in [sqrt(1/2), sqrt(2)); the series' first omitted term is below 1e-10.
inline __m256 log2_ps(__m256 x) {
  const __m256i bits = _mm256_castps_si256(x);
  __m256i exponent = _mm256_sub_epi32(_mm256_srli_epi32(bits, 23), _mm256_set1_epi32(127));
  __m256 m = _mm256_castsi256_ps(_mm256_or_si256(_mm256_and_si256(bits, _mm256_set1_epi32(0x007FFFFF)), _mm256_set1_epi32(0x3F800000)));
  const __m256 big = _mm256_cmp_ps(m, _mm256_set1_ps(1.41421356f), _CMP_GT_OQ);
  m = _mm256_blendv_ps(m, _mm256_mul_ps(m, _mm256_set1_ps(0.5f)), big);
  exponent = _mm256_sub_epi32(exponent, _mm256_castps_si256(big));  // mask -1: exponent + 1
  const __m256 one = _mm256_set1_ps(1.0f);
  const __m256 t = _mm256_div_ps(_mm256_sub_ps(m, one), _mm256_add_ps(m, one));
  const __m256 t2 = _mm256_mul_ps(t, t);
  __m256 p = _mm256_set1_ps(1.0f / 11);
  p = _mm256_fmadd_ps(p, t2, _mm256_set1_ps(1.0f / 9));
  p = _mm256_fmadd_ps(p, t2, _mm256_set1_ps(1.0f / 7));
  p = _mm256_fmadd_ps(p, t2, _mm256_set1_ps(1.0f / 5));
  p = _mm256_fmadd_ps(p, t2, _mm256_set1_ps(1.0f / 3));
  p = _mm256_fmadd_ps(p, t2, one);
  const __m256 ln_m = _mm256_mul_ps(_mm256_mul_ps(p, t), _mm256_set1_ps(2.0f));
  return _mm256_fmadd_ps(ln_m, _mm256_set1_ps(1.44269504f), _mm256_cvtepi32_ps(exponent));
}

// 2^y for y in about [-120, 0]: 2^round(y) by the exponent bits, 2^f (|f| <= 1/2) by Taylor to
// the 7th power (error below 3e-9).
inline __m256 exp2_ps(__m256 y) {
  const __m256 n = _mm256_round_ps(y, _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  const __m256 g = _mm256_mul_ps(_mm256_sub_ps(y, n), _mm256_set1_ps(0.693147181f));
  __m256 p = _mm256_set1_ps(1.0f / 5040);
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f / 720));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f / 120));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f / 24));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f / 6));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(0.5f));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f));
  p = _mm256_fmadd_ps(p, g, _mm256_set1_ps(1.0f));
  const __m256i scale = _mm256_slli_epi32(_mm256_cvtps_epi32(n), 23);
  return _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), scale));
}

// 255 encode(v) for v already clamped to [0, 1] (measured over 4M samples: within 3.1e-5 of a code
// for sRGB, 2.2e-4 for gamma 2.2, both far inside the 1e-3 fallback margin): one evaluator per
// transfer function, its constants loaded into registers once per row.
struct LinearEval {
  __m256 operator()(__m256 v) const { return _mm256_mul_ps(v, _mm256_set1_ps(255.0f)); }
};

// sRGB by the mantissa polynomial and exponent scale (gamma.h: srgb_poly_, srgb_scale_).
struct SrgbEval {
  SrgbEval(const float* poly, const float* scale) {
    for (int i = 0; i < 9; ++i) c[i] = _mm256_set1_ps(poly[i]);
    scales = _mm256_loadu_ps(scale);
    scale9 = _mm256_set1_ps(scale[8]);
  }
  __m256 operator()(__m256 v) const {
    const __m256 below_one = _mm256_min_ps(v, _mm256_set1_ps(0.99999994f));  // keeps k >= 1
    const __m256i bits = _mm256_castps_si256(below_one);
    const __m256i k_minus_1 = _mm256_sub_epi32(_mm256_set1_epi32(126), _mm256_srli_epi32(bits, 23));
    const __m256 m = _mm256_castsi256_ps(_mm256_or_si256(_mm256_and_si256(bits, _mm256_set1_epi32(0x007FFFFF)), _mm256_set1_epi32(0x3F800000)));
    const __m256 t = _mm256_fmsub_ps(m, _mm256_set1_ps(2.0f), _mm256_set1_ps(3.0f));
    __m256 p = _mm256_fmadd_ps(c[8], t, c[7]);
    p = _mm256_fmadd_ps(p, t, c[6]);
    p = _mm256_fmadd_ps(p, t, c[5]);
    p = _mm256_fmadd_ps(p, t, c[4]);
    p = _mm256_fmadd_ps(p, t, c[3]);
    p = _mm256_fmadd_ps(p, t, c[2]);
    p = _mm256_fmadd_ps(p, t, c[1]);
    p = _mm256_fmadd_ps(p, t, c[0]);
    const __m256 s8 = _mm256_permutevar8x32_ps(scales, _mm256_and_si256(k_minus_1, _mm256_set1_epi32(7)));
    const __m256 s = _mm256_blendv_ps(s8, scale9, _mm256_castsi256_ps(_mm256_cmpeq_epi32(k_minus_1, _mm256_set1_epi32(8))));
    const __m256 power = _mm256_fmsub_ps(p, s, _mm256_set1_ps(0.055f * 255.0f));
    const __m256 linear = _mm256_mul_ps(v, _mm256_set1_ps(12.92f * 255.0f));
    return _mm256_blendv_ps(power, linear, _mm256_cmp_ps(v, _mm256_set1_ps(0.0031308f), _CMP_LE_OQ));
  }
  __m256 c[9];
  __m256 scales, scale9;
};

// Gamma 2.2 through log2 and exp2 (its codes reach far below sRGB's knee, so no short table).
struct Gamma22Eval {
  __m256 operator()(__m256 v) const {
    const __m256 l2 = log2_ps(_mm256_max_ps(v, _mm256_set1_ps(1e-30f)));  // log2 needs a positive normal
    const __m256 e = _mm256_mul_ps(exp2_ps(_mm256_mul_ps(l2, _mm256_set1_ps(1.0f / 2.2f))), _mm256_set1_ps(255.0f));
    return _mm256_and_ps(e, _mm256_cmp_ps(v, _mm256_setzero_ps(), _CMP_GT_OQ));  // 0 stays 0
  }
};

inline void store_codes(__m256i c, uint8_t* out) {
  const __m128i words = _mm_packus_epi32(_mm256_castsi256_si128(c), _mm256_extracti128_si256(c, 1));
  _mm_storel_epi64(reinterpret_cast<__m128i*>(out), _mm_packus_epi16(words, words));
}
#endif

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

namespace {
// Monomial coefficients (in t on [-1, 1]) of the degree-n Chebyshev interpolant of f(m), m = (t + 3) / 2.
template <typename F>
std::array<double, 9> chebyshev_monomial(F f) {
  constexpr int n = 8;
  std::array<double, n + 1> c{};
  for (int j = 0; j <= n; ++j) {
    double sum = 0;
    for (int k = 0; k <= n; ++k) {
      const double theta = CV_PI * (k + 0.5) / (n + 1);
      sum += f((std::cos(theta) + 3) / 2) * std::cos(j * theta);
    }
    c[j] = sum * (j == 0 ? 1.0 : 2.0) / (n + 1);
  }
  // Sum of c_j T_j(t) as a polynomial: T_{j+1} = 2 t T_j - T_{j-1}.
  std::array<double, n + 1> mono{}, prev{}, cur{}, next{};
  prev[0] = 1;  // T0
  cur[1] = 1;   // T1
  for (int i = 0; i <= n; ++i) mono[i] += c[0] * prev[i] + c[1] * cur[i];
  for (int j = 2; j <= n; ++j) {
    next.fill(0);
    for (int i = 0; i < n; ++i) next[i + 1] += 2 * cur[i];
    for (int i = 0; i <= n; ++i) next[i] -= prev[i];
    for (int i = 0; i <= n; ++i) mono[i] += c[j] * next[i];
    prev = cur;
    cur = next;
  }
  return mono;
}
}  // namespace

Encoder::Encoder(TransferFunction tf, DitherMode dither)
    : tf_(tf), dither_(dither), thresholds_(thresholds_for(tf)), decode_(decode_table(tf)) {
  code_table_.resize(kCodeBins);
  for (int i = 0; i < kCodeBins; ++i) {
    const double u = static_cast<double>(i) / (kCodeBins - 1);
    code_table_[i] = code_by_search(static_cast<float>(u * u), thresholds_);
  }
  const std::array<double, 9> poly = chebyshev_monomial([](double m) { return std::pow(m, 1.0 / 2.4); });
  for (int i = 0; i < 9; ++i) srgb_poly_[i] = static_cast<float>(poly[i]);
  for (int k = 1; k <= 9; ++k) srgb_scale_[k - 1] = static_cast<float>(255.0 * 1.055 * std::pow(2.0, -k / 2.4));
  encoded_table_.resize(kEncodedBins + 2);
  for (int i = 0; i <= kEncodedBins + 1; ++i) {
    const double u = std::min(1.0, static_cast<double>(i) / kEncodedBins);
    encoded_table_[i] = static_cast<float>(255.0 * encode(u * u, tf));
  }
}

uint8_t Encoder::encode_exact(float linear) const {
  const float v = clamp01f(linear);
  int c = code_table_[static_cast<int>(std::sqrt(v) * static_cast<float>(kCodeBins - 1))];
  // The table holds the code of the bin's lower edge; at most one threshold lies inside a bin,
  // and float rounding may land one bin off, so one step up or down makes it exact (the tests
  // check this against the search at every threshold).
  c += v >= thresholds_[c + 1];
  c -= v < thresholds_[c];
  return static_cast<uint8_t>(c);
}

float Encoder::encoded_value(float linear) const {
  const float pos = std::sqrt(clamp01f(linear)) * static_cast<float>(kEncodedBins);
  const int j = static_cast<int>(pos);
  return encoded_table_[j] + (pos - static_cast<float>(j)) * (encoded_table_[j + 1] - encoded_table_[j]);
}

#ifdef __AVX2__
namespace {
// Rounds a fast evaluation of 255 encode(L); a lane within 1e-3 of a half code (where the
// evaluation's error could round it the wrong way) sends its 8 samples to the exact lookup.
// Returns how many samples it did; the caller finishes the rest exactly.
template <typename Eval, typename Exact>
int plain_loop(const Eval& eval, const Exact& exact, const float* linear, int count, uint8_t* out) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f), half = _mm256_set1_ps(0.5f);
  const __m256 lo = _mm256_set1_ps(1e-3f), hi = _mm256_set1_ps(1.0f - 1e-3f);
  int i = 0;
  for (; i + 8 <= count; i += 8) {
    // max(v, 0) returns 0 for NaN (its second operand), then min(., 1).
    const __m256 v = _mm256_min_ps(_mm256_max_ps(_mm256_loadu_ps(linear + i), zero), one);
    const __m256 r = _mm256_add_ps(eval(v), half);
    const __m256 fl = _mm256_floor_ps(r);
    const __m256 frac = _mm256_sub_ps(r, fl);
    const __m256 close = _mm256_or_ps(_mm256_cmp_ps(frac, lo, _CMP_LT_OQ), _mm256_cmp_ps(frac, hi, _CMP_GT_OQ));
    if (_mm256_movemask_ps(close) != 0) {
      for (int k = 0; k < 8; ++k) out[i + k] = exact(linear[i + k]);
      continue;
    }
    store_codes(_mm256_cvttps_epi32(fl), out + i);
  }
  return i;
}

template <typename Eval>
void ordered_loop(const Eval& eval, const float* row, const float* linear, int count, uint8_t* out, int x0, int dx) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f), top = _mm256_set1_ps(255.0f);
  const __m256 base = _mm256_load_ps(row);
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), seven = _mm256_set1_epi32(7);
  for (int i = 0; i + 8 <= count; i += 8) {
    const __m256 t = _mm256_permutevar8x32_ps(base, _mm256_and_si256(_mm256_add_epi32(lanes, _mm256_set1_epi32(x0 + i + dx)), seven));
    const __m256 v = _mm256_min_ps(_mm256_max_ps(_mm256_loadu_ps(linear + i), zero), one);
    const __m256 e = _mm256_max_ps(eval(v), zero);
    store_codes(_mm256_cvttps_epi32(_mm256_min_ps(_mm256_add_ps(e, t), top)), out + i);
  }
}
}  // namespace
#endif

void Encoder::encode_plain(const float* linear, int count, uint8_t* out) const {
  int i = 0;
#ifdef __AVX2__
  const auto exact = [this](float v) { return encode_exact(v); };
  switch (tf_) {
    case TransferFunction::kSrgb: i = plain_loop(SrgbEval(srgb_poly_.data(), srgb_scale_.data()), exact, linear, count, out); break;
    case TransferFunction::kGamma22: i = plain_loop(Gamma22Eval(), exact, linear, count, out); break;
    case TransferFunction::kLinear: i = plain_loop(LinearEval(), exact, linear, count, out); break;
  }
#endif
  for (; i < count; ++i) out[i] = encode_exact(linear[i]);
}

void Encoder::encode_ordered(const float* linear, int count, uint8_t* out, int x0, int y, int channel, uint64_t frame) const {
  // The tile shifts every frame; over 64 frames each pixel meets all 64 thresholds once.
  const int phase = static_cast<int>(frame & 63);
  const int dx = (3 * (phase & 7) + 5 * channel) & 7, dy = (5 * (phase >> 3) + 3 * channel) & 7;
  alignas(32) float row[8];
  for (int k = 0; k < 8; ++k) row[k] = (kBayer8[(y + dy) & 7][k] + 0.5f) * (1.0f / 64.0f);
  int i = 0;
#ifdef __AVX2__
  switch (tf_) {
    case TransferFunction::kSrgb: ordered_loop(SrgbEval(srgb_poly_.data(), srgb_scale_.data()), row, linear, count, out, x0, dx); break;
    case TransferFunction::kGamma22: ordered_loop(Gamma22Eval(), row, linear, count, out, x0, dx); break;
    case TransferFunction::kLinear: ordered_loop(LinearEval(), row, linear, count, out, x0, dx); break;
  }
  i = count - count % 8;
#endif
  for (; i < count; ++i) {
    const int c = static_cast<int>(encoded_value(linear[i]) + row[(x0 + i + dx) & 7]);  // >= 0: truncation is floor
    out[i] = static_cast<uint8_t>(c > 255 ? 255 : c);
  }
}

void Encoder::encode_noise(const float* linear, int count, uint8_t* out, int x0, int y, int channel, uint64_t frame) const {
  const uint32_t row_seed = mix32(static_cast<uint32_t>(y) * 0x9e3779b9U ^ static_cast<uint32_t>(channel) * 0x85ebca6bU ^
                                  mix32(static_cast<uint32_t>(frame) ^ static_cast<uint32_t>(frame >> 32) * 0xc2b2ae35U));
  for (int i = 0; i < count; ++i) {
    const uint32_t h = mix32(row_seed ^ (static_cast<uint32_t>(x0 + i) * 0x27d4eb2fU));
    const float t = static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
    const int c = static_cast<int>(encoded_value(linear[i]) + t);
    out[i] = static_cast<uint8_t>(c > 255 ? 255 : c);
  }
}

void Encoder::encode_row(const float* linear, int count, uint8_t* out, int out_step, int x0, int y, int channel,
                         uint64_t frame) const {
  if (out_step != 1) {  // encode contiguously, then spread
    uint8_t buffer[512];
    for (int i = 0; i < count; i += 512) {
      const int n = std::min(512, count - i);
      encode_row(linear + i, n, buffer, 1, x0 + i, y, channel, frame);
      for (int k = 0; k < n; ++k) out[(i + k) * out_step] = buffer[k];
    }
    return;
  }
  switch (dither_) {
    case DitherMode::kNone: return encode_plain(linear, count, out);
    case DitherMode::kOrdered: return encode_ordered(linear, count, out, x0, y, channel, frame);
    case DitherMode::kNoise: return encode_noise(linear, count, out, x0, y, channel, frame);
  }
}

Result<cv::Mat> Encoder::encode_image(const cv::Mat& linear, uint64_t frame) const {
  if (linear.empty()) return InvalidArgument("encode_image: the image is empty");
  if (linear.depth() != CV_32F || (linear.channels() != 1 && linear.channels() != 3))
    return InvalidArgument("encode_image: expected CV_32FC1 or CV_32FC3 linear light, got type " + std::to_string(linear.type()));
  std::vector<cv::Mat> planes;
  cv::split(linear, planes);
  std::vector<cv::Mat> codes(planes.size());
  for (size_t c = 0; c < planes.size(); ++c) {
    codes[c].create(linear.size(), CV_8UC1);
    for (int y = 0; y < linear.rows; ++y)
      encode_row(planes[c].ptr<float>(y), linear.cols, codes[c].ptr<uint8_t>(y), 1, 0, y, static_cast<int>(c), frame);
  }
  cv::Mat out;
  cv::merge(codes, out);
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
