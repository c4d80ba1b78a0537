// A PanelGroup owns every panel of the rig and presents the layers of a frame together: it shows
// each panel its frame, then commits them all, and stamps the present with CLOCK_MONOTONIC. With a
// frame period it also counts missed frames: display slots (t0 + n period) that passed with no new
// frame, and can wait for the next slot like a vsync.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/status.h"
#include "display/panel.h"

namespace fro::display {

struct PanelGroupOptions {
  double frame_rate_hz = 60.0;  // the display slot rate for missed-frame counting; 0: no slots
  bool wait_for_slot = false;   // present() sleeps until the next slot begins (paces a stream)
};
Status validate(const PanelGroupOptions& options);

struct PresentStats {
  uint64_t frames = 0;
  uint64_t missed = 0;
  double last_present_ms = 0;  // time spent in show + commit, the last frame
  double max_present_ms = 0;
  double mean_present_ms = 0;
};

class PanelGroup {
 public:
  PanelGroup(std::vector<std::unique_ptr<Panel>> panels, PanelGroupOptions options);
  // Opens one panel per URI; fails on the first that cannot be opened, naming it.
  static Result<PanelGroup> open(const PanelRegistry& registry, const std::vector<std::string>& uris,
                                 PanelGroupOptions options = {});

  size_t size() const { return panels_.size(); }
  Panel& panel(size_t i) { return *panels_[i]; }
  const std::vector<std::string>& uris() const { return uris_; }

  // One encoded frame (CV_8UC3, the panel's size) per panel, shown together. On error nothing is
  // committed if showing failed, and the error names the panel.
  Result<PresentInfo> present(const std::vector<cv::Mat>& encoded_bgr8);
  const PresentStats& stats() const { return stats_; }

 private:
  std::vector<std::unique_ptr<Panel>> panels_;
  std::vector<std::string> uris_;
  PanelGroupOptions options_;
  PresentStats stats_;
  int64_t first_slot_ns_ = 0;
  int64_t last_slot_ = -1;
};

// CLOCK_MONOTONIC in nanoseconds (the clock of PresentInfo::present_ns).
int64_t monotonic_ns();

}  // namespace fro::display
