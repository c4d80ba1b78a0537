#include "display/panel.h"

namespace fro::display {

void PanelRegistry::add(const std::string& scheme, Factory factory) { factories_[scheme] = std::move(factory); }

Result<std::unique_ptr<Panel>> PanelRegistry::open(const std::string& uri) const {
  const auto colon = uri.find(':');
  if (colon == std::string::npos)
    return InvalidArgument("panel URI '" + uri + "' has no scheme (expected x11:DISPLAY@X,Y,WxH, file:DIR or sim:N)");
  const std::string scheme = uri.substr(0, colon);
  auto it = factories_.find(scheme);
  if (it == factories_.end()) {
    std::string known;
    for (const auto& [k, v] : factories_) known += (known.empty() ? "" : ", ") + k;
    return NotFound("panel URI '" + uri + "': no backend for scheme '" + scheme + "' (known: " + known + ")");
  }
  return it->second(uri.substr(colon + 1));
}

}  // namespace fro::display
