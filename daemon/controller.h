// The controller: turns requests into work under the state machine (docs/DAEMON.md). Quick requests
// are answered at once; long ones (calibrations, solves, sweeps, stage motions) start a job and are
// answered ACCEPTED, followed by PROGRESS events and one DONE event for the client that asked.
// A monitor thread watches the devices: a device that goes away moves the daemon to the fault state,
// and the daemon returns to idle when it comes back.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include <nlohmann/json.hpp>

#include "daemon/job_runner.h"
#include "daemon/server.h"
#include "daemon/state_machine.h"
#include "daemon/stream_pipeline.h"
#include "daemon/workbench.h"

namespace fro::daemon {

struct ControllerOptions {
  std::chrono::milliseconds monitor_period{100};  // stream end, fault recovery
  std::chrono::milliseconds health_period{500};   // device checks while idle
  double progress_min_interval_s = 0.1;           // PROGRESS events per job, at most this often
};

class Controller {
 public:
  using Publish = std::function<void(const std::string& topic, nlohmann::json event, std::optional<ClientId> target)>;
  // Statistics of the transport, for "status" (the server's; optional).
  using ServerStatsFn = std::function<nlohmann::json()>;

  Controller(std::unique_ptr<Workbench> bench, Publish publish, ControllerOptions options = {});
  ~Controller();

  // The server's handler. Never blocks on long work.
  nlohmann::json handle(Session& session, const Request& request);

  void set_shutdown_hook(std::function<void()> hook) { shutdown_hook_ = std::move(hook); }
  void set_server_stats(ServerStatsFn fn) { server_stats_ = std::move(fn); }
  // Cancels the job, stops the stream, joins every thread. Idempotent.
  void shutdown();

  State state() const { return state_.state(); }
  nlohmann::json status_object() const;

 private:
  nlohmann::json start_job(Session& session, const Request& request, State busy, const std::string& kind, JobRunner::Work work);
  nlohmann::json handle_stream_start(Session& session, const Request& request);
  nlohmann::json handle_stream_stop();
  void end_stream(const char* why);
  void monitor();
  void enter_fault(const Status& status);

  std::unique_ptr<Workbench> bench_;
  Publish publish_;
  ControllerOptions options_;
  StateMachine state_;
  std::unique_ptr<JobRunner> jobs_;
  std::function<void()> shutdown_hook_;
  ServerStatsFn server_stats_;

  mutable std::mutex mutex_;  // guards what follows
  std::map<uint64_t, ClientId> job_clients_;
  std::map<uint64_t, std::chrono::steady_clock::time_point> last_progress_;
  std::unique_ptr<StreamPipeline> stream_;
  std::optional<StreamStats> last_stream_stats_;
  nlohmann::json last_results_ = nlohmann::json::object();  // kind -> summary of the last DONE
  std::string last_fault_;
  uint64_t faults_ = 0, recoveries_ = 0;

  std::atomic<bool> stopping_{false};
  std::mutex monitor_mutex_;
  std::condition_variable monitor_cv_;
  std::thread monitor_;
};

}  // namespace fro::daemon
