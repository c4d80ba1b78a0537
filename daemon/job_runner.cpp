#include "daemon/job_runner.h"

#include <chrono>

namespace fro::daemon {

JobRunner::JobRunner(ProgressFn on_progress, DoneFn on_done, PromptFn on_prompt)
    : on_progress_(std::move(on_progress)), on_done_(std::move(on_done)), on_prompt_(std::move(on_prompt)) {}

JobRunner::~JobRunner() { cancel_and_join(); }

void JobRunner::join_finished() {
  if (thread_.joinable() && !running_.load()) thread_.join();
}

Result<uint64_t> JobRunner::start(const std::string& kind, Work work) {
  std::lock_guard lock(mutex_);
  if (running_.load()) return FailedPrecondition(kind + ": job " + std::to_string(current_id_) + " (" + current_kind_ + ") is still running");
  join_finished();
  const uint64_t id = next_id_++;
  current_id_ = id;
  current_kind_ = kind;
  cancel_.store(false);
  running_.store(true);
  thread_ = std::thread([this, id, kind, work = std::move(work)] {
    const auto t0 = std::chrono::steady_clock::now();
    JobContext ctx(
        id, cancel_,
        [this, id, kind](double f, const std::string& m) {
          if (on_progress_) on_progress_(id, kind, f, m);
        },
        [this, id, kind](const std::string& m) {
          if (on_prompt_) on_prompt_(id, kind, m);
        });
    Result<nlohmann::json> result = InternalError(kind + ": the job threw");
    try {
      result = work(ctx);
    } catch (const std::exception& e) {
      result = InternalError(kind + ": " + e.what());
    }
    if (result.ok() && cancel_.load()) result = Cancelled(kind + ": cancelled");
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // `running_` drops before Done runs: Done moves the state machine back to idle, and a client
    // that sees idle may start the next job at once (start() then joins this thread).
    running_.store(false);
    if (on_done_) on_done_(id, kind, result, seconds);
  });
  return id;
}

Status JobRunner::cancel(uint64_t id) {
  std::lock_guard lock(mutex_);
  if (!running_.load()) return NotFound("cancel: no job is running");
  if (id != 0 && id != current_id_)
    return NotFound("cancel: job " + std::to_string(id) + " is not running (job " + std::to_string(current_id_) + " is)");
  cancel_.store(true);
  return Status::Ok();
}

void JobRunner::cancel_and_join() {
  std::lock_guard lock(mutex_);
  cancel_.store(true);
  if (thread_.joinable()) thread_.join();
}

std::string JobRunner::running_kind() const {
  std::lock_guard lock(mutex_);
  return running_.load() ? current_kind_ : std::string();
}

uint64_t JobRunner::running_id() const {
  std::lock_guard lock(mutex_);
  return running_.load() ? current_id_ : 0;
}

}  // namespace fro::daemon
