// The streaming pipeline (docs/DAEMON.md): scene frames -> targets -> FRO (warm start) -> alignment
// -> panels, each stage on its own thread with a bounded queue before it.
//
// Back-pressure is by dropping, never by queueing: a stage whose next queue is full drops the frame
// and counts it. The present stage runs on the display's clock and shows the newest aligned frame;
// when none came since the last slot (the solver fell behind, or a frame failed), the panels keep
// the last good frame and the slot is counted as stale.
#pragma once

#include <any>
#include <atomic>
#include <condition_variable>
#include <chrono>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/status.h"
#include "daemon/bounded_queue.h"

namespace fro::daemon {

// One frame on its way through the stages. `scene` and `targets` are the stages' own business
// (a solver::Scene, the rendered targets); the pipeline only moves them.
struct StreamFrame {
  uint64_t index = 0;
  double scene_time_s = 0;   // the scene's clock (animated scenes, image sequences)
  int64_t source_ns = 0;     // CLOCK_MONOTONIC when the source produced it
  std::any scene;
  std::any targets;
  std::vector<cv::Mat> layers;   // linear layer images from the solver
  std::vector<cv::Mat> encoded;  // display-encoded, aligned, per panel
  double residual = std::numeric_limits<double>::quiet_NaN();  // the solver's weighted RMS residual
  int iterations = 0;
  double solve_ms = 0;
  bool block_update = false;  // the solve updated only what the changed rows see (SolveOptions::skip_unchanged)
};

struct StreamStages {
  std::function<Status(StreamFrame&)> source;   // fills scene (and scene_time_s)
  std::function<Status(StreamFrame&)> targets;  // fills targets
  // Fills layers, residual, iterations; `previous` is the last solved frame (its layers and
  // targets: for a warm start), or null.
  std::function<Status(StreamFrame&, const StreamFrame* previous)> solve;
  std::function<Status(StreamFrame&)> align;    // fills encoded
  std::function<Status(const StreamFrame&)> present;  // shows and commits every panel
  // Optional: called once when the stream stops, so a stage can abandon long work (a solve).
  std::function<void()> on_stop;
};

struct StreamOptions {
  double source_fps = 10.0;   // scene frames produced per second
  double display_fps = 10.0;  // present slots per second
  size_t queue_depth = 2;     // each inter-stage queue
  double duration_s = 0;      // 0: until stop(); when it passes, the stream stops (frames in flight are dropped)
  uint64_t max_frames = 0;    // 0: unlimited; after the last, the frames in flight drain
};
Status validate(const StreamOptions& options);

// What one presented frame reports (the "frame" events).
struct FrameReport {
  uint64_t index = 0;
  double latency_ms = 0;  // source -> present
  double solve_ms = 0;
  double residual = 0;
  int iterations = 0;
  bool block_update = false;  // StreamFrame::block_update
  double fps = 0;  // new frames presented per second over the last second
  nlohmann::json to_json() const;
};

struct StreamStats {
  uint64_t produced = 0;
  uint64_t presented = 0;
  uint64_t dropped_before_targets = 0, dropped_before_solve = 0, dropped_before_align = 0, dropped_before_present = 0;
  uint64_t failed = 0;       // a stage returned an error for the frame
  uint64_t stale_slots = 0;  // display slots that kept the last good frame
  uint64_t slots = 0;
  size_t max_queue_fill = 0;  // the fullest any queue got (<= queue_depth)
  double elapsed_s = 0;
  double achieved_fps = 0;  // presented / elapsed
  double latency_ms_mean = 0, latency_ms_p95 = 0, latency_ms_max = 0;
  double residual_mean = 0, residual_last = 0;
  double solve_ms_mean = 0;
  uint64_t block_frames = 0;  // presented frames whose solve updated a block only
  std::string last_error;
  uint64_t dropped() const { return dropped_before_targets + dropped_before_solve + dropped_before_align + dropped_before_present; }
  nlohmann::json to_json() const;
};

class StreamPipeline {
 public:
  using FrameFn = std::function<void(const FrameReport&)>;
  // A stage error with a code that means the hardware went away (disconnected, device, io) stops
  // the stream; this reports it.
  using FaultFn = std::function<void(const Status&)>;

  static Result<std::unique_ptr<StreamPipeline>> start(StreamStages stages, StreamOptions options, FrameFn on_frame = {},
                                                       FaultFn on_fault = {});
  ~StreamPipeline();  // stops and joins

  void stop();
  // Waits until the stream ends on its own (duration, max_frames, a fault) or `timeout` passes.
  bool wait(std::chrono::milliseconds timeout);
  bool running() const { return !finished_.load(); }
  StreamStats stats() const;

 private:
  StreamPipeline(StreamStages stages, StreamOptions options, FrameFn on_frame, FaultFn on_fault);
  void run_source();
  void run_stage(BoundedQueue<StreamFrame>& in, BoundedQueue<StreamFrame>* out, uint64_t StreamStats::*dropped,
                 const std::function<Status(StreamFrame&)>& fn);
  void run_solve();
  void run_align();
  void run_present();
  void record_failure(const Status& status);
  void finish();

  StreamStages stages_;
  StreamOptions options_;
  FrameFn on_frame_;
  FaultFn on_fault_;
  BoundedQueue<StreamFrame> to_targets_, to_solve_, to_align_;
  // The newest aligned frame, waiting for its display slot (a mailbox of one).
  std::mutex mailbox_mutex_;
  std::unique_ptr<StreamFrame> mailbox_;

  std::atomic<bool> aligned_done_{false};  // the align stage has ended: no frame will come
  std::atomic<bool> stop_{false};
  std::atomic<bool> finished_{false};
  std::mutex finished_mutex_;
  std::condition_variable finished_cv_;
  std::chrono::steady_clock::time_point t0_, t_end_;

  mutable std::mutex stats_mutex_;
  StreamStats stats_;
  std::vector<double> latencies_ms_;
  std::vector<int64_t> present_times_ns_;  // the last second's, for the per-frame fps
  double residual_sum_ = 0, solve_ms_sum_ = 0;
  std::vector<std::thread> threads_;
};

}  // namespace fro::daemon
