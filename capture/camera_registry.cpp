#include <algorithm>

#include "capture/camera.h"

namespace fro::capture {

void CameraRegistry::add(const std::string& scheme, Factory factory) { factories_[scheme] = std::move(factory); }

Result<std::unique_ptr<Camera>> CameraRegistry::open(const std::string& uri) const {
  const auto colon = uri.find(':');
  if (colon == std::string::npos)
    return InvalidArgument("camera URI '" + uri + "' has no scheme (expected aravis:ID, v4l2:/dev/videoN or sim:)");
  const std::string scheme = uri.substr(0, colon);
  auto it = factories_.find(scheme);
  if (it == factories_.end()) {
    std::string known;
    for (const auto& s : schemes()) known += (known.empty() ? "" : ", ") + s;
    return NotFound("camera URI '" + uri + "': no backend for scheme '" + scheme + "' (known: " + known + ")");
  }
  return it->second(uri.substr(colon + 1));
}

std::vector<std::string> CameraRegistry::schemes() const {
  std::vector<std::string> out;
  for (const auto& [k, v] : factories_) out.push_back(k);
  return out;
}

}  // namespace fro::capture
