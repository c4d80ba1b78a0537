#include "display/alignment.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <sstream>

#include "core/json_fields.h"

namespace fro::display {

namespace {
cv::Point2d centre_of(cv::Size size) { return {(size.width - 1) / 2.0, (size.height - 1) / 2.0}; }

constexpr double kMinScale = 0.5, kMaxScale = 2.0, kMaxOffsetPx = 10000.0;

std::string describe(cv::Point2d p) {
  std::ostringstream os;
  os << "(" << p.x << ", " << p.y << ")";
  return os.str();
}

Result<cv::Point2d> read_pair(JsonFields& f, const std::string& key, NumberRange range) {
  std::vector<double> v = f.numbers(key, range);
  if (!f.ok()) return f.finish();
  if (v.size() != 2) {
    f.fail(key, "must hold two numbers [x, y], got " + std::to_string(v.size()));
    return f.finish();
  }
  return cv::Point2d(v[0], v[1]);
}

Result<ChannelAlignment> channel_from_json(const nlohmann::json& j, const std::string& path) {
  JsonFields f(j, path);
  ChannelAlignment a;
  FRO_ASSIGN_OR_RETURN(a.scale, read_pair(f, "scale", {kMinScale, kMaxScale}));
  FRO_ASSIGN_OR_RETURN(a.offset, read_pair(f, "offset", {-kMaxOffsetPx, kMaxOffsetPx}));
  FRO_RETURN_IF_ERROR(f.finish());
  return a;
}
}  // namespace

const char* channel_name(Channel channel) {
  switch (channel) {
    case Channel::kR: return "r";
    case Channel::kG: return "g";
    case Channel::kB: return "b";
  }
  return "?";
}

Result<Channel> parse_channel(const std::string& text, const std::string& what) {
  std::string t = text;
  std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (t == "r" || t == "red") return Channel::kR;
  if (t == "g" || t == "green") return Channel::kG;
  if (t == "b" || t == "blue") return Channel::kB;
  return InvalidArgument(what + ": '" + text + "' is not a colour channel (expected r, g or b)");
}

ChannelAlignment ChannelAlignment::cancelling(cv::Point2d m, cv::Point2d t) {
  ChannelAlignment a;
  a.scale = {1.0 / m.x, 1.0 / m.y};
  a.offset = {-t.x / m.x, -t.y / m.y};
  return a;
}

bool LayerAlignment::is_identity() const {
  return std::all_of(channels.begin(), channels.end(), [](const ChannelAlignment& c) { return c.is_identity(); });
}

Status validate(const ChannelAlignment& a, const std::string& what) {
  auto scale_ok = [](double s) { return std::isfinite(s) && s >= kMinScale && s <= kMaxScale; };
  auto offset_ok = [](double o) { return std::isfinite(o) && std::abs(o) <= kMaxOffsetPx; };
  if (!scale_ok(a.scale.x) || !scale_ok(a.scale.y))
    return InvalidArgument(what + ".scale: must be finite and in [0.5, 2], got " + describe(a.scale));
  if (!offset_ok(a.offset.x) || !offset_ok(a.offset.y))
    return InvalidArgument(what + ".offset: must be finite and within +-10000 px, got " + describe(a.offset));
  return Status::Ok();
}

Status validate(const LayerAlignment& a, const std::string& what) {
  for (Channel c : kChannels) FRO_RETURN_IF_ERROR(validate(a[c], what + "." + channel_name(c)));
  return Status::Ok();
}

Status validate(const ColorAlignment& a, const std::string& what) {
  for (size_t i = 0; i < a.layers.size(); ++i)
    FRO_RETURN_IF_ERROR(validate(a.layers[i], what + ".layers[" + std::to_string(i) + "]"));
  return Status::Ok();
}

cv::Point2d source_point(const ChannelAlignment& a, cv::Size size, cv::Point2d shown) {
  const cv::Point2d k = centre_of(size);
  return {k.x + (shown.x - k.x - a.offset.x) / a.scale.x, k.y + (shown.y - k.y - a.offset.y) / a.scale.y};
}

cv::Point2d shown_point(const ChannelAlignment& a, cv::Size size, cv::Point2d source) {
  const cv::Point2d k = centre_of(size);
  return {k.x + a.scale.x * (source.x - k.x) + a.offset.x, k.y + a.scale.y * (source.y - k.y) + a.offset.y};
}

nlohmann::json to_json(const LayerAlignment& a) {
  nlohmann::json j = nlohmann::json::object();
  for (Channel c : kChannels)
    j[channel_name(c)] = {{"scale", {a[c].scale.x, a[c].scale.y}}, {"offset", {a[c].offset.x, a[c].offset.y}}};
  return j;
}

nlohmann::json to_json(const ColorAlignment& a) {
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : a.layers) layers.push_back(to_json(l));
  return {{"layers", layers}};
}

Result<LayerAlignment> layer_alignment_from_json(const nlohmann::json& j, const std::string& path) {
  JsonFields f(j, path);
  LayerAlignment a;
  for (Channel c : kChannels) {
    const nlohmann::json& ch = f.object(channel_name(c));
    if (!f.ok()) return f.finish();
    FRO_ASSIGN_OR_RETURN(a[c], channel_from_json(ch, f.child_path(channel_name(c))));
  }
  FRO_RETURN_IF_ERROR(f.finish());
  return a;
}

Result<ColorAlignment> color_alignment_from_json(const nlohmann::json& j, const std::string& path) {
  JsonFields f(j, path);
  const nlohmann::json& layers = f.array("layers");
  if (!f.ok()) return f.finish();
  ColorAlignment a;
  for (size_t i = 0; i < layers.size(); ++i) {
    FRO_ASSIGN_OR_RETURN(LayerAlignment l, layer_alignment_from_json(layers[i], f.child_path("layers", i)));
    a.layers.push_back(l);
  }
  FRO_RETURN_IF_ERROR(f.finish());
  return a;
}

}  // namespace fro::display
