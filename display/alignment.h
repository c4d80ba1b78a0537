// The per-layer, per-colour alignment correction (docs/ALIGNMENT.md is the definition): calib/
// measures and writes it, display/ applies it on output. Coordinates are pixels of the layer image
// as the viewer sees it (row 0 at the top, x to the right, pixel centres at integers), before any
// mirror flip of the panel (docs/DISPLAY.md).
#pragma once

#include <array>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::display {

// Colour channels by name. Images are BGR in memory (OpenCV), so use bgr_index() to address them.
enum class Channel { kR = 0, kG = 1, kB = 2 };
inline constexpr std::array<Channel, 3> kChannels = {Channel::kR, Channel::kG, Channel::kB};
// 0 for b, 1 for g, 2 for r: the plane of a BGR cv::Mat that holds `channel`.
constexpr int bgr_index(Channel channel) { return 2 - static_cast<int>(channel); }
// "r", "g", "b".
const char* channel_name(Channel channel);
// "r"/"red", "g"/"green", "b"/"blue" (any case); the error names `what`.
Result<Channel> parse_channel(const std::string& text, const std::string& what);

// One channel's correction: shown(x) = layer(k + (x - k - offset) / scale), k the image centre.
struct ChannelAlignment {
  cv::Point2d scale{1.0, 1.0};
  cv::Point2d offset{0.0, 0.0};  // pixels

  bool is_identity() const { return scale == cv::Point2d(1, 1) && offset == cv::Point2d(0, 0); }
  // The correction that cancels an optical mapping y = k + m (x - k) + t (docs/ALIGNMENT.md):
  // scale = 1 / m, offset = -t / m.
  static ChannelAlignment cancelling(cv::Point2d magnification, cv::Point2d shift);
};

// One layer's three corrections, indexed by Channel.
struct LayerAlignment {
  std::array<ChannelAlignment, 3> channels{};
  ChannelAlignment& operator[](Channel c) { return channels[static_cast<size_t>(c)]; }
  const ChannelAlignment& operator[](Channel c) const { return channels[static_cast<size_t>(c)]; }
  bool is_identity() const;
};

// The rig's alignment: one LayerAlignment per layer (layer 0 first, the order of --panel).
struct ColorAlignment {
  std::vector<LayerAlignment> layers;
  static ColorAlignment identity(size_t layer_count) { return {std::vector<LayerAlignment>(layer_count)}; }
};

// Scales must be finite and within [0.5, 2] (a lens that magnifies a channel by 2 is a wiring
// fault, not chromatic aberration); offsets finite and under 10000 px. `what` names it in errors.
Status validate(const ChannelAlignment& alignment, const std::string& what);
Status validate(const LayerAlignment& alignment, const std::string& what);
Status validate(const ColorAlignment& alignment, const std::string& what);

// Where the warp samples the layer image for output pixel `shown` of a `size` image, and back.
cv::Point2d source_point(const ChannelAlignment& alignment, cv::Size size, cv::Point2d shown);
cv::Point2d shown_point(const ChannelAlignment& alignment, cv::Size size, cv::Point2d source);

// JSON form, the one calibration files hold under their alignment key:
//   {"layers": [{"r": {"scale": [sx, sy], "offset": [ox, oy]}, "g": {...}, "b": {...}}, ...]}
// Reading is strict (core/json_fields.h): unknown keys and out-of-range values are refused with
// the field's path; `path` prefixes it ("calibration.json: alignment").
nlohmann::json to_json(const ColorAlignment& alignment);
nlohmann::json to_json(const LayerAlignment& alignment);
Result<ColorAlignment> color_alignment_from_json(const nlohmann::json& j, const std::string& path);
Result<LayerAlignment> layer_alignment_from_json(const nlohmann::json& j, const std::string& path);

}  // namespace fro::display
