#include "display/patterns.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace fro::display {

namespace {

constexpr int kMaxSide = 16384;

Status validate_size(cv::Size size, const std::string& what) {
  if (size.width <= 0 || size.height <= 0 || size.width > kMaxSide || size.height > kMaxSide)
    return InvalidArgument(what + ".size: must be within 1.." + std::to_string(kMaxSide) + " px per side, got " +
                           std::to_string(size.width) + "x" + std::to_string(size.height));
  return Status::Ok();
}

Status validate_colour(const PatternColour& c, const std::string& what) {
  if (!(c.level >= 0.0f && c.level <= 1.0f))
    return InvalidArgument(what + ".colour.level: must be in [0, 1], got " + std::to_string(c.level));
  return Status::Ok();
}

bool finite(cv::Point2d p) { return std::isfinite(p.x) && std::isfinite(p.y); }

// Length of [a, b] inside pixel p's span [p - 0.5, p + 0.5].
double overlap(double a, double b, int p) { return std::max(0.0, std::min(b, p + 0.5) - std::max(a, p - 0.5)); }

// Writes `value` into the lit channels of pixel (x, y) of a CV_32FC3 BGR image.
void put(cv::Mat& img, int x, int y, float value, const std::optional<Channel>& channel) {
  cv::Vec3f& px = img.at<cv::Vec3f>(y, x);
  if (channel) px[bgr_index(*channel)] = value;
  else px = cv::Vec3f(value, value, value);
}

}  // namespace

cv::Mat black_image(cv::Size size) { return cv::Mat(size, CV_32FC3, cv::Scalar::all(0)); }

Status validate(const CrossPattern& p) {
  FRO_RETURN_IF_ERROR(validate_size(p.size, "cross"));
  FRO_RETURN_IF_ERROR(validate_colour(p.colour, "cross"));
  if (!finite(p.centre)) return InvalidArgument("cross.centre: must be finite");
  if (!(p.line_width_px > 0 && p.line_width_px <= 1000))
    return InvalidArgument("cross.line_width_px: must be in (0, 1000], got " + std::to_string(p.line_width_px));
  if (!(p.arm_length_px >= p.line_width_px / 2 && p.arm_length_px <= 1e5))
    return InvalidArgument("cross.arm_length_px: must be at least half the line width and at most 1e5, got " +
                           std::to_string(p.arm_length_px));
  return Status::Ok();
}

Result<cv::Mat> render_cross(const CrossPattern& p) {
  FRO_RETURN_IF_ERROR(validate(p));
  cv::Mat img = black_image(p.size);
  const double h = p.line_width_px / 2, L = p.arm_length_px;
  const double cx = p.centre.x, cy = p.centre.y;
  // Only the pixels within the cross's bounding box can be lit.
  const int x_lo = std::max(0, static_cast<int>(std::floor(cx - L))), x_hi = std::min(p.size.width - 1, static_cast<int>(std::ceil(cx + L)));
  const int y_lo = std::max(0, static_cast<int>(std::floor(cy - L))), y_hi = std::min(p.size.height - 1, static_cast<int>(std::ceil(cy + L)));
  for (int y = y_lo; y <= y_hi; ++y) {
    const double thin_y = overlap(cy - h, cy + h, y), long_y = overlap(cy - L, cy + L, y);
    for (int x = x_lo; x <= x_hi; ++x) {
      const double thin_x = overlap(cx - h, cx + h, x), long_x = overlap(cx - L, cx + L, x);
      // Area of the union of the two bars in this pixel: horizontal + vertical - their square.
      const double cover = long_x * thin_y + thin_x * long_y - thin_x * thin_y;
      if (cover > 0) put(img, x, y, static_cast<float>(p.colour.level * cover), p.colour.channel);
    }
  }
  return img;
}

Status validate(const DotGridPattern& p) {
  FRO_RETURN_IF_ERROR(validate_size(p.size, "dots"));
  FRO_RETURN_IF_ERROR(validate_colour(p.colour, "dots"));
  if (p.count.width < 1 || p.count.height < 1 || p.count.width > 1000 || p.count.height > 1000)
    return InvalidArgument("dots.count: must be 1..1000 per axis, got " + std::to_string(p.count.width) + "x" +
                           std::to_string(p.count.height));
  if (!finite(p.pitch_px) || p.pitch_px.x <= 0 || p.pitch_px.y <= 0)
    return InvalidArgument("dots.pitch_px: must be finite and positive");
  if (p.centre && !finite(*p.centre)) return InvalidArgument("dots.centre: must be finite");
  if (!(p.sigma_px >= 0.5 && p.sigma_px <= 100))
    return InvalidArgument("dots.sigma_px: must be in [0.5, 100] (below 0.5 px the sampled dot's centre is biased), got " +
                           std::to_string(p.sigma_px));
  return Status::Ok();
}

std::vector<cv::Point2d> dot_centres(const DotGridPattern& p) {
  const cv::Point2d c = p.centre.value_or(cv::Point2d((p.size.width - 1) / 2.0, (p.size.height - 1) / 2.0));
  std::vector<cv::Point2d> out;
  out.reserve(static_cast<size_t>(p.count.area()));
  for (int j = 0; j < p.count.height; ++j)
    for (int i = 0; i < p.count.width; ++i)
      out.emplace_back(c.x + (i - (p.count.width - 1) / 2.0) * p.pitch_px.x, c.y + (j - (p.count.height - 1) / 2.0) * p.pitch_px.y);
  return out;
}

Result<cv::Mat> render_dot_grid(const DotGridPattern& p) {
  FRO_RETURN_IF_ERROR(validate(p));
  cv::Mat img = black_image(p.size);
  // 5 sigma: the cut-off's asymmetry on the pixel grid moves a centroid by under 1e-5 px.
  const double reach = 5 * p.sigma_px, inv2s2 = 1.0 / (2 * p.sigma_px * p.sigma_px);
  for (const cv::Point2d& d : dot_centres(p)) {
    const int x_lo = std::max(0, static_cast<int>(std::ceil(d.x - reach))), x_hi = std::min(p.size.width - 1, static_cast<int>(std::floor(d.x + reach)));
    const int y_lo = std::max(0, static_cast<int>(std::ceil(d.y - reach))), y_hi = std::min(p.size.height - 1, static_cast<int>(std::floor(d.y + reach)));
    for (int y = y_lo; y <= y_hi; ++y)
      for (int x = x_lo; x <= x_hi; ++x) {
        const double r2 = (x - d.x) * (x - d.x) + (y - d.y) * (y - d.y);
        if (r2 > reach * reach) continue;
        const float v = static_cast<float>(p.colour.level * std::exp(-r2 * inv2s2));
        // Dots closer than their reach add up, clipped at full level.
        const cv::Vec3f& old = img.at<cv::Vec3f>(y, x);
        const float prev = p.colour.channel ? old[bgr_index(*p.colour.channel)] : old[0];
        put(img, x, y, std::min(1.0f, prev + v), p.colour.channel);
      }
  }
  return img;
}

Status validate(const GratingPattern& p) {
  FRO_RETURN_IF_ERROR(validate_size(p.size, "grating"));
  if (!(p.period_px >= 2 && p.period_px <= 1e6))
    return InvalidArgument("grating.period_px: must be at least 2 px (the Nyquist limit), got " + std::to_string(p.period_px));
  if (!std::isfinite(p.angle_deg) || !std::isfinite(p.phase_rad)) return InvalidArgument("grating: angle_deg and phase_rad must be finite");
  if (!(p.amplitude >= 0) || !(p.mean - p.amplitude >= 0) || !(p.mean + p.amplitude <= 1)) {
    std::ostringstream os;
    os << "grating: mean +- amplitude must stay within [0, 1], got mean " << p.mean << ", amplitude " << p.amplitude;
    return InvalidArgument(os.str());
  }
  return Status::Ok();
}

Result<cv::Mat> render_grating(const GratingPattern& p) {
  FRO_RETURN_IF_ERROR(validate(p));
  cv::Mat img = black_image(p.size);
  const double a = p.angle_deg * CV_PI / 180.0, kx = (p.size.width - 1) / 2.0, ky = (p.size.height - 1) / 2.0;
  const double fx = 2 * CV_PI * std::cos(a) / p.period_px, fy = 2 * CV_PI * std::sin(a) / p.period_px;
  for (int y = 0; y < p.size.height; ++y)
    for (int x = 0; x < p.size.width; ++x) {
      const double c = std::cos(fx * (x - kx) + fy * (y - ky) + p.phase_rad);
      const double wave = p.square ? (c >= 0 ? 1.0 : -1.0) : c;
      put(img, x, y, static_cast<float>(p.mean + p.amplitude * wave), p.channel);
    }
  return img;
}

}  // namespace fro::display
