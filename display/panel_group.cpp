#include "display/panel_group.h"

#include <cmath>
#include <ctime>
#include <thread>

namespace fro::display {

int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000LL + ts.tv_nsec;
}

Status validate(const PanelGroupOptions& options) {
  if (!std::isfinite(options.frame_rate_hz) || options.frame_rate_hz < 0 || options.frame_rate_hz > 1000)
    return InvalidArgument("panel group: frame_rate_hz must be in [0, 1000] (0: no display slots), got " +
                           std::to_string(options.frame_rate_hz));
  if (options.wait_for_slot && options.frame_rate_hz == 0)
    return InvalidArgument("panel group: wait_for_slot needs a frame_rate_hz above 0");
  return Status::Ok();
}

PanelGroup::PanelGroup(std::vector<std::unique_ptr<Panel>> panels, PanelGroupOptions options)
    : panels_(std::move(panels)), options_(options) {
  for (size_t i = 0; i < panels_.size(); ++i) uris_.push_back("panel " + std::to_string(i));
}

Result<PanelGroup> PanelGroup::open(const PanelRegistry& registry, const std::vector<std::string>& uris, PanelGroupOptions options) {
  FRO_RETURN_IF_ERROR(validate(options));
  if (uris.empty()) return InvalidArgument("panel group: no panel URIs given");
  std::vector<std::unique_ptr<Panel>> panels;
  for (size_t i = 0; i < uris.size(); ++i) {
    Result<std::unique_ptr<Panel>> p = registry.open(uris[i]);
    if (!p.ok()) return p.status().with_context("panel " + std::to_string(i) + " (" + uris[i] + ")");
    panels.push_back(std::move(p).value());
  }
  PanelGroup group(std::move(panels), options);
  group.uris_ = uris;
  return group;
}

Result<PresentInfo> PanelGroup::present(const std::vector<cv::Mat>& encoded_bgr8) {
  if (encoded_bgr8.size() != panels_.size())
    return InvalidArgument("present: got " + std::to_string(encoded_bgr8.size()) + " frames for " +
                           std::to_string(panels_.size()) + " panels");
  const bool slotted = options_.frame_rate_hz > 0;
  const double period_ns = slotted ? 1e9 / options_.frame_rate_hz : 0;
  if (slotted && options_.wait_for_slot && last_slot_ >= 0) {
    // Like vsync: a frame that is early waits for the start of the slot after the last one shown.
    const int64_t next_start = first_slot_ns_ + static_cast<int64_t>(std::llround((last_slot_ + 1) * period_ns));
    const int64_t wait = next_start - monotonic_ns();
    if (wait > 0) std::this_thread::sleep_for(std::chrono::nanoseconds(wait));
  }
  const int64_t start = monotonic_ns();
  for (size_t i = 0; i < panels_.size(); ++i) {
    Status s = panels_[i]->show(encoded_bgr8[i]);
    if (!s.ok()) return s.with_context(uris_[i]);
  }
  for (size_t i = 0; i < panels_.size(); ++i) {
    Status s = panels_[i]->commit();
    if (!s.ok()) return s.with_context(uris_[i]);
  }
  const int64_t now = monotonic_ns();

  if (slotted) {
    if (last_slot_ < 0) {
      first_slot_ns_ = now;
      last_slot_ = 0;
    } else {
      const int64_t slot = static_cast<int64_t>(std::floor((now - first_slot_ns_) / period_ns));
      // Every slot strictly between the last frame's and this one's showed no new frame.
      if (slot > last_slot_ + 1) stats_.missed += static_cast<uint64_t>(slot - last_slot_ - 1);
      last_slot_ = std::max(slot, last_slot_);
    }
  }
  const double ms = (now - start) / 1e6;
  stats_.last_present_ms = ms;
  stats_.max_present_ms = std::max(stats_.max_present_ms, ms);
  stats_.mean_present_ms += (ms - stats_.mean_present_ms) / static_cast<double>(stats_.frames + 1);
  PresentInfo info;
  info.present_ns = now;
  info.frame_index = stats_.frames++;
  info.missed = stats_.missed;
  return info;
}

}  // namespace fro::display
