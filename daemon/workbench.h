// What the controller asks of the rig. The controller owns the protocol, the state machine, jobs
// and events; a Workbench does the work with the modules (solver, calib, display, capture,
// firmware-host). RigWorkbench (rig_workbench.h) is the real one; tests may give their own to
// exercise the controller's state handling with controllable timing and faults.
//
// Threading: the controller calls at most one long method at a time (from its job thread), plus
// check_devices()/reconnect() from its monitor thread while no job runs, plus the quick ones
// (describe, stage status) from the I/O thread at any time. Implementations lock accordingly; a
// quick method must never wait for a long one.
#pragma once

#include <nlohmann/json.hpp>

#include "core/status.h"
#include "daemon/job_runner.h"
#include "daemon/requests.h"
#include "daemon/stream_pipeline.h"

namespace fro::daemon {

struct StreamSetup {
  StreamStages stages;
  StreamOptions options;
  nlohmann::json description;  // what is streamed, for the reply
};

class Workbench {
 public:
  virtual ~Workbench() = default;

  // The rig: id, layers, backends and what has been done (for "status"). Quick.
  virtual nlohmann::json describe() const = 0;
  // Ok, or the error naming the device that went away (code disconnected or device_error).
  virtual Status check_devices() = 0;
  // Tries to reopen whatever went away; Ok once every device answers again.
  virtual Status reconnect() = 0;

  virtual Result<nlohmann::json> load_scene(const LoadSceneRequest& request) = 0;
  virtual Result<nlohmann::json> solve(const SolveRequest& request, JobContext& job) = 0;
  virtual Result<nlohmann::json> show(const ShowRequest& request) = 0;
  virtual Result<nlohmann::json> calibrate_axis(const CalibrateAxisRequest& request, JobContext& job) = 0;
  // A key for the interactive axis calibration that is running (FailedPrecondition when none is).
  virtual Status axis_key(const AxisKeyRequest& request) = 0;
  virtual Result<nlohmann::json> calibrate_color(const CalibrateColorRequest& request, JobContext& job) = 0;
  virtual Result<nlohmann::json> sweep(const SweepRequest& request, JobContext& job) = 0;
  // "status" is quick and may be called in any state; the motions run as jobs.
  virtual Result<nlohmann::json> stage_status() = 0;
  virtual Result<nlohmann::json> stage_motion(const StageRequest& request, JobContext& job) = 0;
  virtual Result<StreamSetup> stream(const StreamStartRequest& request) = 0;
  // Called once a stream has ended, with its statistics (the workbench may keep them for reports).
  virtual void stream_ended(const StreamStats& stats) { (void)stats; }
  // Simulated rigs only: the simulator's hidden truth, for reports that show it beside an estimate
  // (the daemon's own code never reads it).
  virtual Result<nlohmann::json> sim_truth() { return Unsupported("sim_truth: this rig is not simulated"); }
  // Simulated rigs only: pulls or plugs back a device's cable.
  virtual Result<nlohmann::json> sim_fault(const SimFaultRequest& request) {
    (void)request;
    return Unsupported("sim_fault: this rig is not simulated");
  }
};

// True for the codes that mean hardware went away or broke: the daemon enters its fault state.
bool is_device_fault(const Status& status);

}  // namespace fro::daemon
