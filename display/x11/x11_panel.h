// The x11 backend: one borderless full-screen OpenCV highgui (Qt) window per panel, at a given
// rectangle of an X screen. URI: x11:[DISPLAY]@X,Y,WxH, e.g. "x11::99@0,0,700x350" (display :99,
// the panel's top-left corner at (0, 0), 700 x 350 pixels); "x11:@700,0,700x350" uses $DISPLAY.
//
// highgui keeps one connection to one X display per process and must be driven from one thread:
// every x11 panel of a process names the same display and is used from the thread that opened it.
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "display/panel.h"

namespace fro::display::x11 {

struct X11PanelSpec {
  std::string display;  // ":99", "host:0.1"; empty: $DISPLAY
  cv::Rect rect;        // on the display's default screen
};

// Parses the part of the URI after "x11:"; errors name the URI and the expected form.
Result<X11PanelSpec> parse_x11_uri(const std::string& rest);

// Opens a panel (checks that the display answers and the rectangle fits on its screen first).
Result<std::unique_ptr<Panel>> open_x11_panel(const X11PanelSpec& spec);

// Keeps the x11 windows painted for `duration` (their event loop turns every 10 ms), e.g. while a
// frame is held on the panels; sleeps when no x11 panel is open.
Status pump_events(std::chrono::milliseconds duration);

// A screenshot of the whole root window, taken the way a person at the bench would check the
// panels: `xwd -root -silent` then /usr/bin/convert to PNG (full path: another convert may come
// first in PATH). BGR, 8-bit. Unsupported when xwd or convert is missing.
Result<cv::Mat> capture_screen(const std::string& display);

}  // namespace fro::display::x11
