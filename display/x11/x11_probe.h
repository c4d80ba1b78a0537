// Asks an X server whether it is there, without Qt: Qt aborts the whole process when it cannot
// open its display, so the x11 backend asks first. Xlib stays in x11_probe.cpp (its headers
// define macros, Status among them, that clash with ours).
#pragma once

#include <string>

namespace fro::display::x11 {

struct XScreenInfo {
  bool reachable = false;
  int width = 0, height = 0, depth = 0;  // of the display's default screen
};

XScreenInfo probe_display(const std::string& display_name);

}  // namespace fro::display::x11
