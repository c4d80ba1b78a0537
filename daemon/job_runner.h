// Long work (calibrations, solves, sweeps) runs on its own thread so the control socket keeps
// answering. Each job reports progress and can be cancelled; how it ended is data (a Result).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "core/status.h"

namespace fro::daemon {

class JobContext {
 public:
  using ProgressFn = std::function<void(double fraction, const std::string& message)>;
  using PromptFn = std::function<void(const std::string& message)>;
  JobContext(uint64_t id, const std::atomic<bool>& cancel, ProgressFn progress, PromptFn prompt = nullptr)
      : id_(id), cancel_(cancel), progress_(std::move(progress)), prompt_(std::move(prompt)) {}

  uint64_t id() const { return id_; }
  bool cancelled() const { return cancel_.load(std::memory_order_relaxed); }
  // The Cancelled status work returns when cancelled() turns true.
  Status cancelled_status(const std::string& what) const { return Cancelled(what + ": cancelled"); }
  // fraction in [0, 1] (clamped); rate-limited by the receiver, so call it as often as is natural.
  void progress(double fraction, const std::string& message) const {
    if (progress_) progress_(fraction < 0 ? 0 : fraction > 1 ? 1 : fraction, message);
  }
  // A line a person at the job's client must read and answer (the interactive calibration's status
  // after each key): never rate-limited, unlike progress.
  void prompt(const std::string& message) const {
    if (prompt_) prompt_(message);
  }
  const std::atomic<bool>& cancel_flag() const { return cancel_; }

 private:
  uint64_t id_;
  const std::atomic<bool>& cancel_;
  ProgressFn progress_;
  PromptFn prompt_;
};

class JobRunner {
 public:
  using Work = std::function<Result<nlohmann::json>(JobContext& job)>;
  using ProgressFn = std::function<void(uint64_t id, const std::string& kind, double fraction, const std::string& message)>;
  using DoneFn = std::function<void(uint64_t id, const std::string& kind, const Result<nlohmann::json>& result, double seconds)>;
  using PromptFn = std::function<void(uint64_t id, const std::string& kind, const std::string& message)>;

  JobRunner(ProgressFn on_progress, DoneFn on_done, PromptFn on_prompt = nullptr);
  ~JobRunner();  // cancels and joins

  // Starts `work` on the job thread. FailedPrecondition when a job is still running.
  Result<uint64_t> start(const std::string& kind, Work work);
  // Asks the running job to stop. NotFound when none runs (or `id` is not the running one).
  Status cancel(uint64_t id = 0);
  // Cancels the running job (if any) and waits for it.
  void cancel_and_join();
  bool running() const { return running_.load(); }
  std::string running_kind() const;
  uint64_t running_id() const;

 private:
  void join_finished();
  ProgressFn on_progress_;
  DoneFn on_done_;
  PromptFn on_prompt_;
  mutable std::mutex mutex_;
  std::thread thread_;
  std::atomic<bool> running_{false};
  std::atomic<bool> cancel_{false};
  uint64_t next_id_ = 1, current_id_ = 0;
  std::string current_kind_;
};

}  // namespace fro::daemon
