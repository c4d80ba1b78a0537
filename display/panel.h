// Panel output backends (display/x11/, display/file/, and the simulated panels, which sim/
// implements and registers). One PanelOutput drives every panel of the rig, so the layers of a
// frame are presented together.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"

namespace fro::display {

struct PresentInfo {
  int64_t present_ns = 0;   // CLOCK_MONOTONIC when the frame was handed to the panels
  uint64_t frame_index = 0;
  uint64_t missed = 0;      // frames whose deadline passed before they could be shown, so far
};

class Panel {
 public:
  virtual ~Panel() = default;
  virtual cv::Size size() const = 0;
  // Shows one display-encoded frame (CV_8UC3, BGR, gamma-encoded) on this panel; it becomes visible
  // at the next commit of the PanelGroup that owns it.
  virtual Status show(const cv::Mat& encoded_bgr8) = 0;
  // Makes the last shown frame visible.
  virtual Status commit() = 0;
};

// Opens panels by URI: "x11::99@0,0,700x350", "file:DIR", "sim:0" (layer 0 of the simulated rig).
class PanelRegistry {
 public:
  using Factory = std::function<Result<std::unique_ptr<Panel>>(const std::string& rest)>;
  void add(const std::string& scheme, Factory factory);
  Result<std::unique_ptr<Panel>> open(const std::string& uri) const;

 private:
  std::map<std::string, Factory> factories_;
};

// Adds x11 and file. sim/ adds "sim".
void add_hardware_backends(PanelRegistry& registry);

}  // namespace fro::display
