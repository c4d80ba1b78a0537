#include "daemon/stream_pipeline.h"

#include <time.h>

#include <algorithm>
#include <cmath>

namespace fro::daemon {

namespace {

using Clock = std::chrono::steady_clock;
constexpr auto kPollPeriod = std::chrono::milliseconds(20);
constexpr size_t kLatencyWindow = 4096;  // latencies kept for the percentile (a ring)

int64_t now_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
}

bool is_hardware_fault(const Status& s) {
  return s.code() == ErrorCode::kDisconnected || s.code() == ErrorCode::kDevice || s.code() == ErrorCode::kIo;
}

}  // namespace

Status validate(const StreamOptions& o) {
  if (!(o.source_fps > 0 && o.source_fps <= 1000)) return InvalidArgument("stream.source_fps: must be in (0, 1000], got " + std::to_string(o.source_fps));
  if (!(o.display_fps > 0 && o.display_fps <= 1000)) return InvalidArgument("stream.display_fps: must be in (0, 1000], got " + std::to_string(o.display_fps));
  if (o.queue_depth < 1 || o.queue_depth > 64) return InvalidArgument("stream.queue_depth: must be in [1, 64], got " + std::to_string(o.queue_depth));
  if (!(o.duration_s >= 0 && std::isfinite(o.duration_s))) return InvalidArgument("stream.duration_s: must be >= 0");
  return Status::Ok();
}

nlohmann::json FrameReport::to_json() const {
  return {{"class", "FRAME"}, {"index", index}, {"latency_ms", latency_ms}, {"solve_ms", solve_ms},
          {"residual", std::isfinite(residual) ? nlohmann::json(residual) : nlohmann::json(nullptr)},
          {"iterations", iterations}, {"block_update", block_update}, {"fps", fps}};
}

nlohmann::json StreamStats::to_json() const {
  return {{"produced", produced},
          {"presented", presented},
          {"dropped", dropped()},
          {"dropped_by_queue",
           {{"targets", dropped_before_targets}, {"solve", dropped_before_solve}, {"align", dropped_before_align},
            {"present", dropped_before_present}}},
          {"failed", failed},
          {"slots", slots},
          {"stale_slots", stale_slots},
          {"max_queue_fill", max_queue_fill},
          {"elapsed_s", elapsed_s},
          {"achieved_fps", achieved_fps},
          {"latency_ms", {{"mean", latency_ms_mean}, {"p95", latency_ms_p95}, {"max", latency_ms_max}}},
          {"residual", {{"mean", residual_mean}, {"last", residual_last}}},
          {"solve_ms_mean", solve_ms_mean},
          {"block_frames", block_frames},
          {"last_error", last_error}};
}

StreamPipeline::StreamPipeline(StreamStages stages, StreamOptions options, FrameFn on_frame, FaultFn on_fault)
    : stages_(std::move(stages)),
      options_(options),
      on_frame_(std::move(on_frame)),
      on_fault_(std::move(on_fault)),
      to_targets_(options.queue_depth),
      to_solve_(options.queue_depth),
      to_align_(options.queue_depth) {}

Result<std::unique_ptr<StreamPipeline>> StreamPipeline::start(StreamStages stages, StreamOptions options, FrameFn on_frame,
                                                              FaultFn on_fault) {
  FRO_RETURN_IF_ERROR(validate(options));
  if (!stages.source || !stages.targets || !stages.solve || !stages.align || !stages.present)
    return InvalidArgument("stream: every stage (source, targets, solve, align, present) must be set");
  std::unique_ptr<StreamPipeline> p(new StreamPipeline(std::move(stages), options, std::move(on_frame), std::move(on_fault)));
  p->t0_ = Clock::now();
  StreamPipeline* self = p.get();
  p->threads_.emplace_back([self] { self->run_source(); });
  p->threads_.emplace_back([self] {
    self->run_stage(self->to_targets_, &self->to_solve_, &StreamStats::dropped_before_solve, self->stages_.targets);
  });
  p->threads_.emplace_back([self] { self->run_solve(); });
  p->threads_.emplace_back([self] { self->run_align(); });
  p->threads_.emplace_back([self] { self->run_present(); });
  return p;
}

StreamPipeline::~StreamPipeline() {
  stop();
  for (auto& t : threads_)
    if (t.joinable()) t.join();
}

void StreamPipeline::stop() {
  if (!stop_.exchange(true) && stages_.on_stop) stages_.on_stop();
  to_targets_.close();
  to_solve_.close();
  to_align_.close();
}

void StreamPipeline::finish() {
  stop();
  {
    std::lock_guard lock(stats_mutex_);
    t_end_ = Clock::now();
  }
  {
    std::lock_guard lock(finished_mutex_);
    finished_.store(true);
  }
  finished_cv_.notify_all();
}

bool StreamPipeline::wait(std::chrono::milliseconds timeout) {
  std::unique_lock lock(finished_mutex_);
  return finished_cv_.wait_for(lock, timeout, [&] { return finished_.load(); });
}

void StreamPipeline::record_failure(const Status& status) {
  if (stop_.load() && status.code() == ErrorCode::kCancelled) return;  // abandoned at the stop
  {
    std::lock_guard lock(stats_mutex_);
    ++stats_.failed;
    stats_.last_error = status.to_string();
  }
  if (is_hardware_fault(status)) {
    if (on_fault_) on_fault_(status);
    stop();
  }
}

void StreamPipeline::run_source() {
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options_.source_fps));
  auto next = Clock::now();
  for (uint64_t index = 0; !stop_.load(); ++index) {
    if (options_.max_frames && index >= options_.max_frames) break;
    const double t = std::chrono::duration<double>(Clock::now() - t0_).count();
    if (options_.duration_s > 0 && t >= options_.duration_s) {
      stop();  // the time is up: whatever is in flight is abandoned
      break;
    }
    StreamFrame frame;
    frame.index = index;
    frame.scene_time_s = static_cast<double>(index) / options_.source_fps;
    frame.source_ns = now_ns();
    Status s = stages_.source(frame);
    {
      std::lock_guard lock(stats_mutex_);
      ++stats_.produced;
    }
    if (!s.ok()) {
      record_failure(s);
    } else if (!to_targets_.try_push(std::move(frame))) {
      std::lock_guard lock(stats_mutex_);
      ++stats_.dropped_before_targets;
    }
    next += period;
    const auto now = Clock::now();
    if (next < now) next = now;  // fell behind: do not burst to catch up
    while (!stop_.load() && Clock::now() < next) std::this_thread::sleep_for(std::min<Clock::duration>(next - Clock::now(), kPollPeriod));
  }
  // The source is done: let the frames in flight drain, then the present stage ends the stream.
  to_targets_.close();
}

void StreamPipeline::run_stage(BoundedQueue<StreamFrame>& in, BoundedQueue<StreamFrame>* out, uint64_t StreamStats::*dropped,
                               const std::function<Status(StreamFrame&)>& fn) {
  while (!stop_.load()) {
    std::optional<StreamFrame> frame = in.pop(kPollPeriod);
    if (!frame) {
      if (stop_.load() || in.closed()) break;
      continue;
    }
    Status s = fn(*frame);
    if (!s.ok()) {
      record_failure(s);
      continue;
    }
    if (!out->try_push(std::move(*frame))) {
      std::lock_guard lock(stats_mutex_);
      ++(stats_.*dropped);
    }
  }
  out->close();
}

void StreamPipeline::run_solve() {
  std::unique_ptr<StreamFrame> previous;  // warm start: the last solved frame's layers
  while (!stop_.load()) {
    std::optional<StreamFrame> frame = to_solve_.pop(kPollPeriod);
    if (!frame) {
      if (stop_.load() || to_solve_.closed()) break;
      continue;
    }
    const auto t = Clock::now();
    Status s = stages_.solve(*frame, previous.get());
    frame->solve_ms = std::chrono::duration<double, std::milli>(Clock::now() - t).count();
    if (!s.ok()) {
      record_failure(s);
      continue;
    }
    if (!previous) previous = std::make_unique<StreamFrame>();
    previous->index = frame->index;
    previous->layers.clear();
    for (const auto& l : frame->layers) previous->layers.push_back(l.clone());
    previous->targets = frame->targets;  // shared, immutable: the solve stage may compare the next frame's with it
    previous->residual = frame->residual;
    if (!to_align_.try_push(std::move(*frame))) {
      std::lock_guard lock(stats_mutex_);
      ++stats_.dropped_before_align;
    }
  }
  to_align_.close();
}

void StreamPipeline::run_align() {
  while (!stop_.load()) {
    std::optional<StreamFrame> frame = to_align_.pop(kPollPeriod);
    if (!frame) {
      if (stop_.load() || to_align_.closed()) break;
      continue;
    }
    Status s = stages_.align(*frame);
    if (!s.ok()) {
      record_failure(s);
      continue;
    }
    std::lock_guard lock(mailbox_mutex_);
    if (mailbox_) {
      // The display has not taken the previous one yet: the newer frame replaces it.
      std::lock_guard slock(stats_mutex_);
      ++stats_.dropped_before_present;
    }
    mailbox_ = std::make_unique<StreamFrame>(std::move(*frame));
  }
  aligned_done_.store(true);
}

void StreamPipeline::run_present() {
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / options_.display_fps));
  auto next = Clock::now() + period;
  bool shown_any = false;
  for (;;) {
    while (!stop_.load() && Clock::now() < next) std::this_thread::sleep_for(std::min<Clock::duration>(next - Clock::now(), kPollPeriod));
    next += period;
    if (next < Clock::now()) next = Clock::now() + period;
    std::unique_ptr<StreamFrame> frame;
    {
      std::lock_guard lock(mailbox_mutex_);
      frame = std::move(mailbox_);
    }
    const bool upstream_done = aligned_done_.load();
    if (!frame) {
      if (stop_.load() || upstream_done) break;
      std::lock_guard lock(stats_mutex_);
      ++stats_.slots;
      if (shown_any) ++stats_.stale_slots;  // the panels keep the last good frame
      continue;
    }
    Status s = stages_.present(*frame);
    if (!s.ok()) {
      record_failure(s);
      if (stop_.load()) break;
      continue;
    }
    shown_any = true;
    const int64_t t = now_ns();
    FrameReport report;
    report.index = frame->index;
    report.latency_ms = static_cast<double>(t - frame->source_ns) / 1e6;
    report.solve_ms = frame->solve_ms;
    report.residual = frame->residual;
    report.iterations = frame->iterations;
    report.block_update = frame->block_update;
    {
      std::lock_guard lock(stats_mutex_);
      ++stats_.slots;
      ++stats_.presented;
      present_times_ns_.push_back(t);
      while (!present_times_ns_.empty() && t - present_times_ns_.front() > 1000000000) present_times_ns_.erase(present_times_ns_.begin());
      const double window_s = present_times_ns_.size() > 1 ? static_cast<double>(t - present_times_ns_.front()) / 1e9 : 0;
      report.fps = window_s > 0 ? static_cast<double>(present_times_ns_.size() - 1) / window_s : 0;
      if (latencies_ms_.size() < kLatencyWindow) latencies_ms_.push_back(report.latency_ms);
      else latencies_ms_[stats_.presented % kLatencyWindow] = report.latency_ms;
      stats_.latency_ms_max = std::max(stats_.latency_ms_max, report.latency_ms);
      if (std::isfinite(report.residual)) {
        residual_sum_ += report.residual;
        stats_.residual_last = report.residual;
      }
      solve_ms_sum_ += report.solve_ms;
      if (report.block_update) ++stats_.block_frames;
    }
    if (on_frame_) on_frame_(report);
  }
  finish();
}

StreamStats StreamPipeline::stats() const {
  std::lock_guard lock(stats_mutex_);
  StreamStats s = stats_;
  s.elapsed_s = std::chrono::duration<double>((finished_.load() ? t_end_ : Clock::now()) - t0_).count();
  s.achieved_fps = s.elapsed_s > 0 ? static_cast<double>(s.presented) / s.elapsed_s : 0;
  s.max_queue_fill = std::max({to_targets_.high_water(), to_solve_.high_water(), to_align_.high_water()});
  if (!latencies_ms_.empty()) {
    std::vector<double> sorted = latencies_ms_;
    std::sort(sorted.begin(), sorted.end());
    double sum = 0;
    for (double v : sorted) sum += v;
    s.latency_ms_mean = sum / static_cast<double>(sorted.size());
    s.latency_ms_p95 = sorted[std::min(sorted.size() - 1, static_cast<size_t>(0.95 * static_cast<double>(sorted.size())))];
  }
  if (s.presented) {
    s.residual_mean = residual_sum_ / static_cast<double>(s.presented);
    s.solve_ms_mean = solve_ms_sum_ / static_cast<double>(s.presented);
  }
  return s;
}

}  // namespace fro::daemon
