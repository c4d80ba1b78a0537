#include "display/x11/x11_probe.h"

#include <X11/Xlib.h>

namespace fro::display::x11 {

XScreenInfo probe_display(const std::string& display_name) {
  XScreenInfo info;
  ::Display* d = XOpenDisplay(display_name.c_str());
  if (d == nullptr) return info;
  const int screen = DefaultScreen(d);
  info.reachable = true;
  info.width = DisplayWidth(d, screen);
  info.height = DisplayHeight(d, screen);
  info.depth = DefaultDepth(d, screen);
  XCloseDisplay(d);
  return info;
}

}  // namespace fro::display::x11
